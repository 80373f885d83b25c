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
    assert st.localization["converged"] and not st.localization["from_taken_region"]
    T_true = np.asarray(truth["T_world_object_before"])
    assert np.linalg.norm(st.T_before[:3, 3] - T_true[:3, 3]) < 0.002
    assert abs(st.T_before[:3, 2] @ T_true[:3, 2]) > 0.999
    assert st.repetitive  # the turning strokes
