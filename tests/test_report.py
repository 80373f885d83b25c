"""The HTML report: from an analysed simulated recording, from a folder alone, the index."""

from __future__ import annotations

import json
import pathlib
import re
import sys

import numpy as np
import pytest

from grasptrace.cli import main
from grasptrace.report import (
    ASSETS_DIR,
    ReportError,
    load_report_data,
    read_profiles,
    write_index,
    write_report,
)

SIM_SEED = 3


def analyzed_output(tmp_path_factory) -> pathlib.Path:
    """A simulated paper-cylinder recording analysed into a folder (made once per session).

    Returns the output folder; its recording is ``<folder>.rec`` beside it. Callers must not
    modify the folder: they copy it first.
    """
    from grasptrace.pipeline import analyze_to_folder
    from grasptrace.simulate import simulate

    base = tmp_path_factory.getbasetemp() / "report-fixture"
    out = base / "cyl-out"
    if not (out / "task.json").is_file():
        base.mkdir(exist_ok=True)
        rec = simulate("paper-cylinder", base / "cyl", seed=SIM_SEED, overwrite=True)
        analyze_to_folder(rec, out, quiet=True, force=True)
    return out


def copy_output(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    """A copy of an output folder without its report (the recording path stays absolute)."""
    import shutil

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("report.html", ASSETS_DIR))
    return dst


def sinusoid_folder(root: pathlib.Path, *, freq=0.8, rate=20.0, duration=30.0) -> pathlib.Path:
    """A hand-written results folder: one subtask whose manipulation phase (6–24 s) holds a
    sinusoidal fingertip area at ``freq`` Hz; the recording it names does not exist."""
    root.mkdir(parents=True)
    t = np.arange(0.0, duration, 1.0 / rate)
    area = 4e-3 + np.where((t >= 6.0) & (t <= 24.0), 1e-3 * np.sin(2 * np.pi * freq * t), 0.0)
    speed = 0.05 + 0.01 * np.cos(t)
    sweep = 1e-4 * np.ones_like(t)
    phase = np.where(t < 6.0, "pregrasp", np.where(t <= 24.0, "manipulation", "depart"))
    lines = ["t,area_m2,speed_m_s,sweep_rate_m3_s,phase"] + [
        f"{a:.6f},{b:.9g},{c:.9g},{d:.9g},{e}"
        for a, b, c, d, e in zip(t, area, speed, sweep, phase, strict=True)
    ]
    (root / "profiles.csv").write_text("\n".join(lines) + "\n")
    task = {
        "format": "grasptrace-task/1",
        "recording": str(root.parent / "no-such-recording"),
        "description": "hand-written fixture <with markup>",
        "hand": "right",
        "timeline": {"rate_hz": rate, "start": 0.0, "end": float(t[-1]), "frames": t.size},
        "subtasks": [
            {
                "index": 0,
                "phases": {
                    "pregrasp": [0.0, 6.0],
                    "manipulation": [6.0, 24.0],
                    "depart": [24.0, float(t[-1])],
                },
                "grasp_time": 6.0,
                "release_time": 24.0,
                "grasp_frame_time": 6.0,
                "object": None,
                "grasp": {"id": "none", "class": None, "name": "no grasp", "contacts": []},
                "motion": None,
                "repetitive": [],
            }
        ],
        "warnings": ["a warning with <b>markup</b>"],
        "parameters": {"repetition": {"window_s": 4.0}},
        "provenance": {"grasptrace_version": "0.1.0", "files": []},
    }
    (root / "task.json").write_text(json.dumps(task))
    return root


@pytest.fixture(scope="module")
def cyl(tmp_path_factory) -> pathlib.Path:
    return analyzed_output(tmp_path_factory)


def _snapshot(folder: pathlib.Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_report_from_the_folder_alone(cyl, tmp_path):
    out = copy_output(cyl, tmp_path / "out")
    task = json.loads((out / "task.json").read_text())
    rec = pathlib.Path(task["recording"])
    before_rec, before_parent = _snapshot(rec), sorted(tmp_path.iterdir())
    path = write_report(out, quiet=True)
    assert path == out / "report.html"
    # Only the output folder was written: the recording and the folder's parent are untouched.
    assert _snapshot(rec) == before_rec
    assert sorted(tmp_path.iterdir()) == before_parent
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left
    page = path.read_text()
    files = {p.name for p in (out / ASSETS_DIR).iterdir()}
    n = len(task["subtasks"])
    grasped = [st["index"] for st in task["subtasks"] if st["grasp"]["id"] != "none"]
    assert {"profiles.png", "plotly.min.js"} <= files
    assert {f"grasp_{i}.png" for i in grasped} <= files
    assert {f"object_{i}.png" for i in range(n)} <= files
    # Every image and script the page references exists in the folder.
    refs = re.findall(r"""(?:src|href)=['"]([^'"#]+)['"]""", page)
    assert refs
    for ref in refs:
        assert (out / ref).is_file(), ref
    assert page.count("plotly.min.js") == 1
    for i in grasped:
        assert f'id="view-grasp-{i}"' in page
    assert "volar.cylindrical.type2" in page
    assert "Taxonomy decision path" in page and "Virtual fingers" in page
    # The recording is 7.8 s: shorter than the spectrogram window, and the report says so.
    assert "shorter than the 9.5 s spectrogram window" in page
    # Provenance: every input file's hash and the parameters.
    for f in task["provenance"]["files"]:
        assert f["sha256"] in page
    assert "[registration]" in page
    size = sum(p.stat().st_size for p in out.rglob("*") if p.name != "task.json")
    assert size < 6e6


def test_report_from_the_analysis_matches_the_folder_alone(cyl, tmp_path):
    from grasptrace.config import config_from_dict
    from grasptrace.io import load_recording
    from grasptrace.pipeline import analyze

    out = copy_output(cyl, tmp_path / "out")
    task = json.loads((out / "task.json").read_text())
    analysis = analyze(load_recording(task["recording"]), config_from_dict(task["parameters"]))
    a = load_report_data(out, analysis)
    b = load_report_data(out)
    assert [g.subtask for g in a.grasps] == [g.subtask for g in b.grasps]
    for ga, gb in zip(a.grasps, b.grasps, strict=True):
        assert ga.time == pytest.approx(gb.time)
        np.testing.assert_allclose(ga.hand_after.a, gb.hand_after.a, atol=1e-9)
        np.testing.assert_allclose(ga.object_vertices_W, gb.object_vertices_W, atol=1e-9)
    np.testing.assert_allclose(a.area, b.area, rtol=1e-8, atol=1e-12)
    write_report(out, analysis, quiet=True)
    assert (out / ASSETS_DIR / "profiles.png").is_file()


def test_grasp_scene_geometry(cyl):
    data = load_report_data(cyl)
    task = data.task
    g = data.grasps[0]
    st = next(s for s in task["subtasks"] if s["index"] == g.subtask)
    T = np.array(st["grasp"]["reorientation"]["T_world_correction"])
    # The re-oriented hand is the measured hand moved by the Pass-2 correction.
    a0 = g.hand_before.a[0]
    np.testing.assert_allclose(g.hand_after.a[0], a0 @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    # The grasp frame is the one nearest grasp_frame_time.
    assert g.time == pytest.approx(st["grasp_frame_time"], abs=0.51 / task["timeline"]["rate_hz"])
    # The contacts lie on the posed object's surface (within the mesh's facet error).
    assert len(g.contact_positions_W) == len(st["grasp"]["contacts"]) > 0
    np.testing.assert_allclose(np.linalg.norm(g.contact_normals_W, axis=1), 1.0, atol=1e-6)
    o = data.objects[0]
    T_before = np.array(st["object"]["T_world_object_before"])
    centre = o.model_before_W.mean(axis=0)
    assert np.linalg.norm(centre - T_before[:3, 3]) < 0.08
    # Range points are cropped around the object.
    d = np.linalg.norm(o.range_before_W - T_before[:3, 3], axis=1)
    assert d.max() < 0.3 and len(o.range_before_W) > 100


def test_report_without_recording_shows_the_spectrogram(tmp_path):
    out = sinusoid_folder(tmp_path / "sine")
    page = write_report(out, quiet=True).read_text()
    assert "was not found" in page  # the recording named in task.json
    assert (out / ASSETS_DIR / "spectrogram.png").is_file()
    assert not (out / ASSETS_DIR / "grasp_0.png").exists()
    data = load_report_data(out)
    spec = data.spectrogram
    assert spec is not None and spec.window_s == 4.0  # the parameters in task.json
    assert len(spec.intervals) == 1
    start, end, f, _ = spec.intervals[0]
    assert f == pytest.approx(0.8, abs=0.05)
    assert 5.0 < start < 9.0 and 21.0 < end < 25.0
    assert spec.peak_freqs.size and np.all(np.abs(spec.peak_freqs - 0.8) < 0.1)
    # Escaped text from task.json, never raw markup.
    assert "&lt;with markup&gt;" in page and "<b>markup</b>" not in page
    assert f'<td class="num">{f:.3f}</td>' in page  # the interval's frequency, in a table


def test_rebuilding_replaces_the_old_figures(tmp_path):
    out = sinusoid_folder(tmp_path / "sine")
    write_report(out, quiet=True)
    stale = out / ASSETS_DIR / "grasp_7.png"
    stale.write_bytes(b"old")
    write_report(out, quiet=True)
    assert not stale.exists()
    assert (out / ASSETS_DIR / "profiles.png").is_file()


def test_without_plotly_the_report_keeps_static_figures(cyl, tmp_path, monkeypatch):
    out = copy_output(cyl, tmp_path / "out")
    # A fresh import of scene3d, with plotly not importable.
    monkeypatch.delitem(sys.modules, "grasptrace.report.scene3d", raising=False)
    monkeypatch.setitem(sys.modules, "plotly", None)
    page = write_report(out, quiet=True).read_text()
    assert "plotly is not installed" in page
    assert not (out / ASSETS_DIR / "plotly.min.js").exists()
    assert "plotly.min.js" not in page
    assert '<img src="report_files/grasp_0.png"' in page


def test_quiet_when_not_a_terminal(tmp_path, capsys):
    out = sinusoid_folder(tmp_path / "sine")
    write_report(out)  # stderr is not a TTY under pytest
    assert capsys.readouterr().err == ""


def test_read_profiles_errors(tmp_path):
    p = tmp_path / "profiles.csv"
    p.write_text("t,area\n0,1\n")
    with pytest.raises(ReportError, match="line 1: expected the header"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,x,,,a\n")
    with pytest.raises(ReportError, match=r"line 3: 'area_m2': expected a number, found 'x'"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,1,,\n")
    with pytest.raises(ReportError, match="line 3: expected 5 fields, found 4"):
        read_profiles(p)
    p.write_text("t,area_m2,speed_m_s,sweep_rate_m3_s,phase\n0,1,,,a\n0.1,2,,,b\n")
    t, area, speed, sweep, phase = read_profiles(p)
    np.testing.assert_allclose(area, [1.0, 2.0])
    assert speed is None and sweep is None and list(phase) == ["a", "b"]


def test_cli_report_and_index(tmp_path, capsys):
    root = tmp_path / "results"
    a = sinusoid_folder(root / "a")
    b = sinusoid_folder(root / "group" / "b")
    (root / ".b.tmp-xyz").mkdir()
    (root / ".b.tmp-xyz" / "task.json").write_text("{}")  # a half-written output: skipped
    assert main(["report", "-q", str(a)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (a / "report.html").is_file() and not (b / "report.html").exists()
    assert main(["report", "--index", str(root)]) == 0
    index = (root / "index.html").read_text()
    assert (b / "report.html").is_file()  # missing reports are made
    assert "href='a/report.html'" in index and "href='group/b/report.html'" in index
    assert "src='group/b/report_files/profiles.png'" in index
    assert ".b.tmp" not in index
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "task.json: not found" in capsys.readouterr().err


def test_index_of_nothing_is_an_error(tmp_path):
    with pytest.raises(ReportError, match="no folder under it holds a task.json"):
        write_index(tmp_path)


def test_long_recording_display_spectrogram_is_decimated():
    """Over 30,000 frames the display spectrogram runs at a reduced rate, says so, and still
    shows the signal's frequency."""
    import numpy as np

    from grasptrace.report.data import DISPLAY_MAX_FRAMES, _spectrogram

    t = np.arange(0, 400, 0.01)  # 40,000 frames at 100 Hz
    assert t.size > DISPLAY_MAX_FRAMES
    area = 0.005 + 0.001 * np.sin(2 * np.pi * 0.8 * t)
    notes: list[str] = []
    spec = _spectrogram(t, area, {"subtasks": [], "parameters": {}}, None, notes)
    assert spec is not None and any("block means of 8 frames" in n for n in notes)
    assert spec.times.size < t.size / 4
    k = np.argmax(spec.magnitude[:, spec.magnitude.shape[1] // 2])
    assert abs(spec.freqs[k] - 0.8) < 0.05
