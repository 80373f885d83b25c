"""Tests of the command line: exit codes, messages, atomic outputs, the recording untouched."""

from __future__ import annotations

import hashlib
import json

import pytest
from bundle_factory import make_bundle

from grasptrace.cli import main


def _hashes(root):
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_help_and_version(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("validate", "simulate", "analyze", "demo"):
        assert cmd in out
    for cmd in ("validate", "simulate", "analyze", "demo"):
        assert main([cmd, "--help"]) == 0
    assert main([]) == 0
    assert main(["--version"]) == 0
    assert main(["nonsense"]) == 2


def test_validate_ok_and_errors(tmp_path, capsys):
    good = make_bundle(tmp_path / "good")
    assert main(["validate", str(good)]) == 0
    out = capsys.readouterr().out
    assert "OK (right hand)" in out and "stream glove" in out and "range before" in out
    bad = make_bundle(tmp_path / "bad")
    (bad / "glove.csv").write_text("t,x\n0,1\n")
    assert main(["validate", str(good), str(bad)]) == 2
    captured = capsys.readouterr()
    assert "glove.csv, line 1: column 2 of the header is 'x'" in captured.err
    assert "Traceback" not in captured.err


def test_analyze_writes_whole_folder_and_never_touches_recording(tmp_path, capsys):
    rec = make_bundle(tmp_path / "rec")
    before = _hashes(rec)
    out = tmp_path / "out"
    assert main(["analyze", str(rec), "-o", str(out), "-q"]) == 0
    assert _hashes(rec) == before
    doc = json.loads((out / "task.json").read_text())
    assert doc["format"] == "grasptrace-task/1" and doc["hand"] == "right"
    assert doc["timeline"]["rate_hz"] == pytest.approx(60.0)
    # This bundle's hand never grasps: no subtask, and the analysis says so.
    assert doc["subtasks"] == []
    assert any("grasp" in w for w in doc["warnings"])
    header = (out / "profiles.csv").read_text().splitlines()[0]
    assert header == "t,area_m2,speed_m_s,sweep_rate_m3_s,phase"
    # No temporary folders are left beside the output.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "rec"]
    # An existing output is kept without --force, replaced with it.
    (out / "marker").write_text("old")
    assert main(["analyze", str(rec), "-o", str(out), "-q"]) == 2
    assert "exists; use --force" in capsys.readouterr().err
    assert (out / "marker").exists()
    assert main(["analyze", str(rec), "-o", str(out), "-q", "--force"]) == 0
    assert not (out / "marker").exists() and (out / "task.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "rec"]


def test_analyze_refuses_output_inside_recording(tmp_path, capsys):
    rec = make_bundle(tmp_path / "rec")
    assert main(["analyze", str(rec), "-o", str(rec / "out")]) == 2
    assert "inside the recording" in capsys.readouterr().err
    assert not (rec / "out").exists()


def test_analyze_bad_input_leaves_no_output(tmp_path, capsys):
    rec = make_bundle(tmp_path / "rec")
    (rec / "tracker.csv").write_text("t,x,y,z,azimuth,elevation,roll\n")
    out = tmp_path / "out"
    assert main(["analyze", str(rec), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "tracker.csv: file has a header row but no samples" in err and "Traceback" not in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]


def test_bad_config(tmp_path, capsys):
    rec = make_bundle(tmp_path / "rec")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[segmentation]\nno_such_key = 1\n")
    assert main(["analyze", str(rec), "-o", str(tmp_path / "o"), "--config", str(cfg)]) == 2
    assert "unknown key segmentation.no_such_key" in capsys.readouterr().err
