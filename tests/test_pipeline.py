"""End-to-end checks of grasptrace.pipeline on simulated recordings (truth.json)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.config import Config
from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.simulate import simulate
from grasptrace.transforms import transform_from_pos_quat_wxyz


@pytest.fixture(scope="module")
def screw(tmp_path_factory):
    out = tmp_path_factory.mktemp("screw") / "screw"
    simulate("paper-screw", out, seed=11)
    return out


def test_the_cap_turned_on_its_jar_is_localized_on_the_jar(screw):
    # The cap is turned in place: the elevation maps show no taken region, so the object is
    # searched for under the hand, standing on the jar up to the top under the fingertips.
    truth = json.loads((screw / "truth.json").read_text())["subtasks"][0]
    an = analyze(load_recording(screw))
    (st,) = an.subtasks
    assert truth["object"] == "cap"
    assert st.object_name == "cap"
    assert st.localization.converged and not st.localization.from_taken_region
    T_true = np.asarray(truth["T_world_object_before"])
    assert np.linalg.norm(st.T_before[:3, 3] - T_true[:3, 3]) < 0.002
    assert abs(st.T_before[:3, 2] @ T_true[:3, 2]) > 0.999
    assert st.repetitive  # the turning strokes
    # the fingers turned it, the arm did not carry it (Pass 3's paths, smoothed)
    assert st.motion.dominant == truth["motion"]["dominant"] == "distal"
    assert st.motion.distal_path_m > 2 * st.motion.proximal_path_m


def test_an_unnamed_grasp_of_a_moved_object_is_searched_again_with_the_wider_radius(tmp_path):
    # A hook whose fingers the tracker error put a few mm off: with a 3 mm cost radius the
    # paper's search leaves them off and the contacts fit no rule. The object moved with the
    # hand, so it was held: the search is repeated at retry_unknown_radius and the hook is
    # named. (The estimate's retry: tests/test_grasp.py.)
    import dataclasses

    from grasptrace.config import Config

    out = tmp_path / "hook"
    simulate("grasp-nonvolar.composite.hook", out, seed=3, bias_deg=(3, 12), label_margin_m=0.003)
    rec = load_recording(out)
    base = Config()
    narrow = dataclasses.replace(base.search, cost_radius=0.003, reorient="paper")
    no_retry = dataclasses.replace(base.grasp, retry_unknown_radius=0.0)
    off = dataclasses.replace(base, search=narrow, grasp=no_retry)
    (st,) = analyze(rec, off).subtasks
    assert st.grasp_id == "unknown"
    assert st.localization.from_taken_region
    an = analyze(rec, dataclasses.replace(base, search=narrow))
    (st,) = an.subtasks
    truth = json.loads((out / "truth.json").read_text())["subtasks"][0]
    assert st.grasp_id == truth["grasp"] == "nonvolar.composite.hook"
    assert any("fit no grasp rule" in w for w in st.grasp.warnings)
    assert any("fit no grasp rule" in w for w in an.warnings)
    from grasptrace.errors import ConfigError
    from grasptrace.grasp import GraspConfig

    with pytest.raises(ConfigError, match="retry_unknown_radius"):
        GraspConfig(retry_unknown_radius=-0.01)


def _orientation_error_deg(path, an) -> float:
    """The corrected hand's orientation error against the truth at the grasp frame."""
    ref = np.loadtxt(path / "truth" / "hand.csv", delimiter=",", skiprows=1, ndmin=2)
    st = an.subtasks[0]
    k = st.grasp_frame
    i = int(np.clip(np.searchsorted(ref[:, 0], an.track.t[k]), 0, len(ref) - 1))
    R_true = transform_from_pos_quat_wxyz(ref[i, 1:4], ref[i, 4:8])[:3, :3]
    C = st.grasp.reorientation.T_W_correction[:3, :3]
    return float(
        np.degrees(Rotation.from_matrix(C @ an.track.T_W_Hs[k][:3, :3] @ R_true.T).magnitude())
    )


def test_the_pose_after_the_task_corrects_the_tracker_error_at_the_grasp(tmp_path):
    # A cylinder in a power grasp, measured with an 8° tracker error held in the tracker's
    # frame (the simulator's "penetrating" model), carried and turned. With the estimate,
    # Pass 2 runs again once 3DTM has found the cylinder after the task, that pose now evidence
    # on the error: the corrected hand comes closer to the true one. (Seeded simulation: on
    # this recording the error falls from 3.6° to 1.8°; BENCHMARKS.md has the suites.) The
    # prior is the one this case was written for, 5°: at the default 7° the first look alone
    # already ends 1.8° off on this recording (and the second 2.3°), while on the development
    # suites the pose after still takes the median error from 4.5-5.2° to 3.2-4.3°
    # (BENCHMARKS.md, issue 16, tenth session).
    path = simulate(
        "grasp-volar.cylindrical.type2", tmp_path / "rec", seed=4, bias_model="penetrating",
        bias_deg=(8.0, 8.0),
    )  # fmt: skip
    rec = load_recording(path)
    base = Config()

    def run(weight):
        search = dataclasses.replace(
            base.search, reorient="estimate", estimate_after_weight=weight, estimate_prior_deg=5.0
        )
        return analyze(rec, dataclasses.replace(base, search=search))

    blind, seen = run(0.0), run(4.0)
    (b,), (s,) = blind.subtasks, seen.subtasks
    assert s.after.registration.converged and s.motion.dominant == "proximal"
    assert b.grasp_id == s.grasp_id == "volar.cylindrical.type2"
    e_blind, e_seen = _orientation_error_deg(path, blind), _orientation_error_deg(path, seen)
    assert e_seen < e_blind - 1.0 and e_seen < 2.5, (e_blind, e_seen)
    # the 3DTM pose after is the first look's; Pass 3's prediction is the new correction's
    np.testing.assert_allclose(s.after.T_W_O, b.after.T_W_O)
