"""Nothing lost, nothing hidden (issue 8): atomic outputs, kills at random, numerical faults.

- ``analyze`` never writes inside the recording (every file hashed before and after).
- OUT is built beside the target and renamed (swapped) into place: a run SIGKILLed at a random
  instant leaves OUT absent or complete (the previous one, or the new one), never partial.
- An existing OUT is replaced only with ``--force``.
- Numerical faults (no convergence, no contact, degenerate polygon) are warnings with a reason
  and a null, never NaN.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from bundle_factory import make_bundle

from grasptrace.cli import main
from grasptrace.errors import OutputError
from grasptrace.output import atomic_output_dir, exchange_paths, write_json
from grasptrace.schema import task_errors


def _hashes(root: pathlib.Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _short_bundle(root: pathlib.Path) -> pathlib.Path:
    return make_bundle(root, duration=1.0)


# ------------------------------------------------------------------------------- atomic output


def test_atomic_output_failure_keeps_previous(tmp_path):
    out = tmp_path / "out"
    with atomic_output_dir(out) as tmp:
        (tmp / "task.json").write_text('{"v": 1}')
    assert json.loads((out / "task.json").read_text()) == {"v": 1}
    with pytest.raises(OutputError, match="exists; use --force"):
        with atomic_output_dir(out):
            pass
    with pytest.raises(RuntimeError):
        with atomic_output_dir(out, force=True) as tmp:
            (tmp / "task.json").write_text('{"v": 2}')
            raise RuntimeError("analysis failed half-way")
    assert json.loads((out / "task.json").read_text()) == {"v": 1}
    with atomic_output_dir(out, force=True) as tmp:
        (tmp / "task.json").write_text('{"v": 3}')
    assert json.loads((out / "task.json").read_text()) == {"v": 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (out.stat().st_mode & 0o777) == 0o777 & ~_umask()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_exchange_paths_swaps(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("a")
    (b / "x").write_text("b")
    if not exchange_paths(a, b):
        pytest.skip("this system cannot exchange two paths atomically")
    assert (a / "x").read_text() == "b" and (b / "x").read_text() == "a"


def test_stale_temporary_folders_of_dead_runs_are_removed(tmp_path):
    proc = subprocess.Popen(["true"])
    proc.wait()
    dead = proc.pid
    stale = tmp_path / f".out.tmp-{dead}-abc"
    stale.mkdir()
    (stale / "task.json").write_text("{")
    alive = tmp_path / f".out.tmp-{os.getpid()}-abc"  # our own: a run in progress
    alive.mkdir()
    other = tmp_path / ".other.tmp-1-x"
    other.mkdir()
    with atomic_output_dir(tmp_path / "out") as tmp:
        (tmp / "task.json").write_text("{}")
    assert not stale.exists() and alive.exists() and other.exists()


def test_write_json_refuses_nan(tmp_path):
    with pytest.raises(OutputError, match="strict JSON"):
        write_json(tmp_path / "t.json", {"x": float("nan")})
    assert not (tmp_path / "t.json").exists()


def test_output_symlink_refused(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "link")
    with pytest.raises(OutputError, match="symbolic link"):
        with atomic_output_dir(tmp_path / "link", force=True):
            pass


# ------------------------------------------------------------------------------- kill at random


def _spawn(rec: pathlib.Path, out: pathlib.Path, force: bool) -> subprocess.Popen:
    argv = [sys.executable, "-m", "grasptrace", "analyze", str(rec), "-o", str(out), "-q"]
    if force:
        argv.append("--force")
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_kill_at_random_leaves_out_absent_or_whole(tmp_path):
    rec = _short_bundle(tmp_path / "rec")
    before = _hashes(rec)
    ref = tmp_path / "ref"
    t0 = time.perf_counter()
    proc = _spawn(rec, ref, False)
    _, err = proc.communicate(timeout=300)
    full = time.perf_counter() - t0
    assert proc.returncode == 0, err.decode()
    ref_doc = json.loads((ref / "task.json").read_text())
    rng = np.random.default_rng(8)
    n_runs, seen = 20, {"absent": 0, "previous": 0, "new": 0}
    # Two runs at a time (separate folders); each is killed at a random instant drawn over the
    # second half of a full run (before that it is only importing).
    for batch in range(n_runs // 2):
        runs = []
        for j in range(2):
            i = 2 * batch + j
            parent = tmp_path / f"run{i}"
            parent.mkdir()
            out = parent / "out"
            previous = i % 2 == 1
            if previous:
                shutil.copytree(ref, out)
                (out / "marker").write_text("previous")
            runs.append((parent, out, previous, _spawn(rec, out, previous),
                         rng.uniform(0.5, 1.05) * full))  # fmt: skip
        start = time.perf_counter()
        for _, _, _, p, delay in sorted(runs, key=lambda r: r[4]):
            time.sleep(max(0.0, start + delay - time.perf_counter()))
            p.send_signal(signal.SIGKILL)
        for parent, out, previous, p, _ in runs:
            p.wait(timeout=300)
            if not out.exists():
                assert not previous, "the previous complete output was lost"
                seen["absent"] += 1
                continue
            doc = json.loads((out / "task.json").read_text())  # parses: whole
            assert (out / "profiles.csv").is_file()
            assert doc["format"] == "grasptrace-task/1"
            assert doc["timeline"] == ref_doc["timeline"]
            seen["previous" if (out / "marker").exists() else "new"] += 1
            # Nothing but OUT and hidden temporary folders of the killed run lie beside it.
            assert all(x.name == "out" or x.name.startswith(".out.") for x in parent.iterdir())
    assert sum(seen.values()) == n_runs
    print(f"kills: {seen}")
    assert _hashes(rec) == before
    # A later run into the same place removes what the killed runs left behind.
    parent = tmp_path / "run0"
    assert main(["analyze", str(rec), "-o", str(parent / "out"), "-q", "--force"]) == 0
    assert sorted(x.name for x in parent.iterdir()) == ["out"]


# ------------------------------------------------------------------------------- analyze


def test_analyze_never_writes_in_recording_and_force(tmp_path, capsys):
    rec = _short_bundle(tmp_path / "rec")
    before = _hashes(rec)
    mtimes = {p: p.stat().st_mtime_ns for p in rec.rglob("*")}
    out = tmp_path / "out"
    assert main(["analyze", str(rec), "-o", str(out), "-q"]) == 0
    first = (out / "task.json").read_bytes()
    assert task_errors(json.loads(first)) == []
    assert main(["analyze", str(rec), "-o", str(out), "-q"]) == 2
    assert "use --force" in capsys.readouterr().err
    assert (out / "task.json").read_bytes() == first
    assert main(["analyze", str(rec), "-o", str(out), "-q", "--force"]) == 0
    assert _hashes(rec) == before
    assert {p: p.stat().st_mtime_ns for p in rec.rglob("*")} == mtimes
    assert sorted(p.name for p in rec.iterdir()) == ["glove.csv", "objects", "range",
                                                     "recording.toml", "tracker.csv"]  # fmt: skip
    # An output path that is a file is refused, the file untouched.
    f = tmp_path / "file"
    f.write_text("keep")
    assert main(["analyze", str(rec), "-o", str(f), "-q", "--force"]) == 2
    assert f.read_text() == "keep"


@pytest.fixture(scope="module")
def sim_analysis(tmp_path_factory):
    from grasptrace.simulate import simulate

    root = tmp_path_factory.mktemp("sim")
    rec = simulate("paper-cylinder", root / "rec", seed=1)
    before = _hashes(rec)
    assert main(["analyze", str(rec), "-o", str(root / "out"), "-q"]) == 0
    assert _hashes(rec) == before
    return json.loads((root / "out" / "task.json").read_text())


def test_simulated_output_is_strict_and_conforms(sim_analysis):
    doc = sim_analysis
    assert task_errors(doc) == []
    json.dumps(doc, allow_nan=False)
    assert len(doc["subtasks"]) >= 1
    # A subtask still held at the end: no release, no refined pose, each said in a warning.
    for st in doc["subtasks"]:
        if st["release_time"] is None:
            assert any(f"subtask {st['index']}" in w and "held" in w for w in doc["warnings"])
            assert st["object"]["after_refined"] is False


# ------------------------------------------------------------------------------- numerical faults


def test_registration_that_does_not_converge_says_so():
    import trimesh

    from grasptrace.registration import register
    from grasptrace.surface import oriented_points_from_mesh

    model = oriented_points_from_mesh(trimesh.creation.box((0.05, 0.04, 0.03)))
    rng = np.random.default_rng(0)
    scene = rng.uniform(-0.5, 0.5, (300, 3))  # noise: nothing to fit
    res = register(model, scene, np.eye(4), np.array([0.0, 0.0, 1.0]))
    assert res.converged is False
    assert res.warnings and all(isinstance(w, str) and w for w in res.warnings)
    assert res.rms is None or np.isfinite(res.rms)


def test_empty_contact_set_gives_null_cohesive_index():
    from grasptrace.contacts import contact_web
    from grasptrace.fingers import virtual_fingers
    from grasptrace.grasp import GraspConfig, recognize_grasp
    from grasptrace.hand import HandModel, glove_to_keypoints_H, segments_from_keypoints
    from grasptrace.surface import OrientedPoints
    from grasptrace.task import grasp_block

    model = HandModel()
    kp = glove_to_keypoints_H(np.zeros((1, 18)), model)
    segs = segments_from_keypoints(kp, np.eye(4)[None], model)
    far = OrientedPoints(np.array([[5.0, 5.0, 5.0]]), np.array([[0.0, 0.0, 1.0]]), 0.005)
    web = contact_web(segs, far)
    assert web.contacts == () and web.n0 == 0
    vf = virtual_fingers(web)
    assert vf.grasp_cohesive_index is None and vf.warnings
    g = recognize_grasp(segs, np.zeros(3), far, config=GraspConfig(reorient=False))
    block = grasp_block(g)
    assert block["grasp_cohesive_index"] is None and block["contacts"] == []
    json.dumps(block, allow_nan=False)


def test_degenerate_fingertip_polygon_is_finite():
    from grasptrace.profiles import compute_profiles

    t = np.arange(0, 2, 0.01)
    tips = np.zeros((t.size, 5, 3))  # all five tips at one point: a degenerate polygon
    origin = np.column_stack([0.1 * t, 0 * t, 0 * t])
    p = compute_profiles(t, tips, origin)
    assert np.isfinite(p.area).all() and np.allclose(p.area, 0.0)
    assert np.isfinite(p.speed).all()
