"""The JSON Schema of task.json shipped in the package, and the checker (with and without
jsonschema)."""

from __future__ import annotations

import copy
import json

import pytest
from bundle_factory import make_bundle

from grasptrace.cli import main
from grasptrace.errors import OutputError
from grasptrace.schema import task_errors, task_schema, validate_task

jsonschema = pytest.importorskip("jsonschema")


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    """A task.json with a grasped, moved object (simulated), as analyze writes it."""
    from grasptrace.simulate import simulate

    root = tmp_path_factory.mktemp("schema")
    rec = simulate("paper-cylinder", root / "rec", seed=1)
    assert main(["analyze", str(rec), "-o", str(root / "out"), "-q"]) == 0
    return json.loads((root / "out" / "task.json").read_text())


def test_schema_is_valid_draft_2020_12():
    schema = task_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["properties"]["format"] == {"const": "grasptrace-task/1"}
    # The analysis.md §7 fields are required.
    sub = schema["$defs"]["subtask"]["required"]
    for key in ("index", "phases", "grasp_time", "release_time", "object", "grasp", "motion",
                "repetitive"):  # fmt: skip
        assert key in sub


def test_real_outputs_conform(doc, tmp_path):
    assert doc["subtasks"] and doc["subtasks"][0]["grasp"]["contacts"]
    assert task_errors(doc, use_jsonschema=True) == []
    assert task_errors(doc, use_jsonschema=False) == []
    validate_task(doc)
    rec = make_bundle(tmp_path / "rec")  # no grasp: no subtask
    assert main(["analyze", str(rec), "-o", str(tmp_path / "out"), "-q"]) == 0
    small = json.loads((tmp_path / "out" / "task.json").read_text())
    assert task_errors(small, use_jsonschema=True) == [] == task_errors(small, use_jsonschema=False)


def _broken(doc):
    """(description, mutate, JSON pointer expected in the first error)."""

    def setp(path, value):
        def m(d):
            node = d
            for p in path[:-1]:
                node = node[p]
            node[path[-1]] = value

        return m

    def delp(path):
        def m(d):
            node = d
            for p in path[:-1]:
                node = node[p]
            del node[path[-1]]

        return m

    s0 = ["subtasks", 0]
    return [
        ("format", setp(["format"], "grasptrace-task/2"), "/format"),
        ("nan", setp(["timeline", "rate_hz"], float("nan")), "/timeline/rate_hz"),
        ("infinity", setp([*s0, "grasp_time"], float("inf")), "/subtasks/0/grasp_time"),
        ("renamed", delp([*s0, "release_time"]), "/subtasks/0"),
        ("class", setp([*s0, "grasp", "class"], "strong"), "/subtasks/0/grasp/class"),
        ("pose", setp([*s0, "object", "T_world_object_before"], [[1, 0], [0, 1]]),
         "/subtasks/0/object/T_world_object_before"),
        ("segment", setp([*s0, "grasp", "contacts", 0, "segment"], "wrist"),
         "/subtasks/0/grasp/contacts/0/segment"),
        ("phase", setp([*s0, "phases", "pregrasp"], [0.0]), "/subtasks/0/phases/pregrasp"),
        ("warnings", setp(["warnings"], [1]), "/warnings/0"),
        ("hand", setp(["hand"], "both"), "/hand"),
        ("dominant", setp([*s0, "motion", "dominant"], "both"), "/subtasks/0/motion/dominant"),
        ("trajectory", setp([*s0, "motion", "trajectory_file"], "../x.csv"),
         "/subtasks/0/motion/trajectory_file"),
        ("bool-as-int", setp([*s0, "index"], True), "/subtasks/0/index"),
    ]  # fmt: skip


@pytest.mark.parametrize("use_jsonschema", [True, False])
def test_broken_documents_are_refused(doc, use_jsonschema):
    for name, mutate, pointer in _broken(doc):
        d = copy.deepcopy(doc)
        mutate(d)
        errors = task_errors(d, use_jsonschema=use_jsonschema)
        assert errors, name
        assert any(e.startswith(pointer) for e in errors), (name, errors)
        with pytest.raises(OutputError, match="does not conform"):
            validate_task(d, use_jsonschema=use_jsonschema)


def test_schema_ships_with_the_package():
    from importlib import resources

    text = resources.files("grasptrace").joinpath("data", "task.schema.json").read_text()
    assert json.loads(text)["$schema"].endswith("2020-12/schema")
