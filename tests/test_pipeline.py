"""End-to-end checks of grasptrace.pipeline on simulated recordings (truth.json)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.simulate import simulate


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


def test_an_unnamed_grasp_of_a_moved_object_is_searched_again_with_the_wider_radius(tmp_path):
    # A hook whose fingers the tracker error put a few mm off: with a 3 mm cost radius the
    # search leaves them off and the contacts fit no rule. The object moved with the hand, so
    # it was held: the search is repeated at retry_unknown_radius and the hook is named.
    import dataclasses

    from grasptrace.config import Config

    out = tmp_path / "hook"
    simulate("grasp-nonvolar.composite.hook", out, seed=3, bias_deg=(3, 12), label_margin_m=0.003)
    rec = load_recording(out)
    base = Config()
    narrow = dataclasses.replace(base.search, cost_radius=0.003)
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
