"""Tests of grasptrace.batch: discovery, hashing, skip-if-done, failures, executors, dask."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
import json
import pathlib
import re
import sys

import pytest
from bundle_factory import make_bundle

from grasptrace import batch
from grasptrace.cli import main
from grasptrace.config import Config, SegmentationConfig


@pytest.fixture(autouse=True)
def _light_report(request, monkeypatch):
    """The HTML report (matplotlib, plotly) costs about a second per recording: the batch
    mechanics are tested with a stand-in that writes a one-line report.html; the real one in
    test_real_report_and_index (and on the dask workers, fresh processes)."""
    if request.node.name == "test_real_report_and_index":
        return
    import grasptrace.report

    def write_report(out_dir, analysis=None, *, quiet=False):
        path = pathlib.Path(out_dir) / "report.html"
        path.write_text(f"<html>{len(analysis.subtasks)} subtasks</html>\n")
        return path

    monkeypatch.setattr(grasptrace.report, "write_report", write_report)


def _tree(tmp_path):
    """ROOT with two good bundles (nested) and one whose glove file is corrupt."""
    root = tmp_path / "root"
    make_bundle(root / "day1" / "a")
    make_bundle(root / "day2" / "b")
    bad = make_bundle(root / "bad")
    (bad / "glove.csv").write_text("t,x\n0,1\n")
    return root


def _read_summary(path):
    with open(path, newline="") as f:
        return {r["recording"]: r for r in csv.DictReader(f)}


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_find_recordings_prunes_bundles_hidden_and_excluded(tmp_path):
    root = _tree(tmp_path)
    make_bundle(root / "day1" / "a" / "inner")  # inside a bundle: part of it, not another one
    make_bundle(root / ".hidden" / "c")
    make_bundle(root / "out" / "d")
    found = batch.find_recordings(root, exclude=[root / "out"])
    assert [p.relative_to(root).as_posix() for p in found] == ["bad", "day1/a", "day2/b"]
    with pytest.raises(batch.GrasptraceError, match="not a folder"):
        batch.find_recordings(tmp_path / "missing")


def test_input_hash_covers_files_names_and_parameters(tmp_path):
    rec = make_bundle(tmp_path / "r")
    h0 = batch.input_hash(rec)
    assert len(h0) == 64 and batch.input_hash(rec, Config()) == h0
    other = Config(segmentation=SegmentationConfig(min_phase_s=0.9))
    assert batch.input_hash(rec, other) != h0
    (rec / "notes.txt").write_text("x")
    h1 = batch.input_hash(rec)
    assert h1 != h0
    (rec / "notes.txt").rename(rec / "notes2.txt")
    h2 = batch.input_hash(rec)
    assert h2 not in (h0, h1)
    (rec / "notes2.txt").unlink()
    assert batch.input_hash(rec) == h0


def test_cli_batch_summary_skip_and_rerun(tmp_path, capsys):
    root = _tree(tmp_path)
    out = tmp_path / "out"
    assert main(["batch", "--no-index", str(root), "-o", str(out), "-j", "1", "-q"]) == 2
    captured = capsys.readouterr()
    assert "3 recording(s): 2 analyzed, 0 skipped (up to date), 1 failed" in captured.out
    assert "failed: bad: " in captured.err and "Traceback" not in captured.err
    with open(out / "summary.csv", newline="") as f:
        assert next(csv.reader(f)) == list(batch.SUMMARY_COLUMNS)
    rows = _read_summary(out / "summary.csv")
    assert list(rows) == ["bad", "day1/a", "day2/b"]
    assert rows["bad"]["status"] == "failed"
    assert "glove.csv, line 1: column 2 of the header is 'x'" in rows["bad"]["message"]
    assert rows["bad"]["subtasks"] == "" and rows["bad"]["input_hash"] != ""
    for name in ("day1/a", "day2/b"):
        r = rows[name]
        assert r["status"] == "ok" and r["message"] == ""
        # make_bundle's hand never grasps: no subtask, and the analysis warns about it.
        assert (r["subtasks"], r["grasps"]) == ("0", "0") and int(r["warnings"]) >= 1
        assert float(r["seconds"]) > 0 and float(r["cpu_seconds"]) > 0
        doc = json.loads((out / name / "task.json").read_text())
        assert doc["format"] == "grasptrace-task/1" and doc["subtasks"] == []
        stamp = json.loads((out / name / "batch.json").read_text())
        assert stamp["input_hash"] == r["input_hash"] == batch.input_hash(root / name)
        assert stamp["warnings"] == len(doc["warnings"])
    assert not (out / "bad").exists()

    # Rerun: the good ones are up to date, the bad one is tried again.
    mtime = (out / "day1/a" / "task.json").stat().st_mtime_ns
    assert main(["batch", "--no-index", str(root), "-o", str(out), "-j", "1", "-q"]) == 2
    rows2 = _read_summary(out / "summary.csv")
    assert [rows2[k]["status"] for k in rows2] == ["failed", "skipped", "skipped"]
    assert rows2["day1/a"]["warnings"] == rows["day1/a"]["warnings"]
    assert rows2["day1/a"]["message"].startswith("up to date (analyzed ")
    assert (out / "day1/a" / "task.json").stat().st_mtime_ns == mtime

    # A changed input is analyzed again; so is everything with --force.
    (root / "day2/b" / "extra.txt").write_text("new file")
    assert main(["batch", "--no-index", str(root), "-o", str(out), "-j", "1", "-q"]) == 2
    rows3 = _read_summary(out / "summary.csv")
    assert (rows3["day1/a"]["status"], rows3["day2/b"]["status"]) == ("skipped", "ok")
    assert main(["batch", "--no-index", str(root), "-o", str(out), "-j", "2", "-q", "--force"]) == 2
    rows4 = _read_summary(out / "summary.csv")
    assert [rows4[k]["status"] for k in rows4] == ["failed", "ok", "ok"]
    # A changed parameter makes every output stale.
    cfg = tmp_path / "p.toml"
    cfg.write_text("[segmentation]\nmin_phase_s = 0.9\n")
    args = ["batch", "--no-index", str(root), "-o", str(out), "-j", "1", "-q"]
    assert main([*args, "--config", str(cfg)]) == 2
    rows5 = _read_summary(out / "summary.csv")
    assert [rows5[k]["status"] for k in rows5] == ["failed", "ok", "ok"]


def test_cli_batch_errors(tmp_path, capsys):
    assert main(["batch", "--help"]) == 0
    assert "--dask-local" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path / "empty"), "-o", str(tmp_path / "o")]) == 2
    assert "no recording bundle" in capsys.readouterr().err
    make_bundle(tmp_path / "one")
    assert main(["batch", str(tmp_path / "one"), "-o", str(tmp_path / "o"), "-j", "0"]) == 2
    assert "-j expects at least 1, found 0" in capsys.readouterr().err
    assert main(["batch", "x", "-o", "y", "-j", "2", "--dask-local", "2"]) == 2  # exclusive


def test_root_that_is_a_bundle_gets_its_name(tmp_path):
    rec = make_bundle(tmp_path / "rec")
    summary = batch.run(batch.find_recordings(rec), tmp_path / "out", root=rec, index=False)
    assert [r.recording for r in summary.rows] == ["rec"]
    assert (tmp_path / "out" / "rec" / "task.json").is_file()


def test_internal_error_is_a_failed_row_and_exit_1(tmp_path, monkeypatch, capsys):
    root = _tree(tmp_path)
    import grasptrace.pipeline

    real = grasptrace.pipeline.analyze_to_folder

    def flaky(rec, out, **kw):
        if rec.endswith("day2/b"):
            raise ZeroDivisionError("boom")
        return real(rec, out, **kw)

    monkeypatch.setattr(grasptrace.pipeline, "analyze_to_folder", flaky)
    assert (
        main(["batch", "--no-index", str(root), "-o", str(tmp_path / "out"), "-j", "1", "-q"]) == 1
    )
    rows = _read_summary(tmp_path / "out" / "summary.csv")
    assert rows["day2/b"]["status"] == "failed"
    assert re.fullmatch(
        r"internal error: ZeroDivisionError: boom \(at test_batch\.py:\d+ in flaky\)",
        rows["day2/b"]["message"],
    )
    assert rows["day1/a"]["status"] == "ok" and rows["bad"]["status"] == "failed"
    assert "internal error" in capsys.readouterr().err


def test_interrupted_run_keeps_done_work(tmp_path):
    root = _tree(tmp_path)
    paths = batch.find_recordings(root)
    out = tmp_path / "out"
    seen = []

    def stop_after_first(row):
        seen.append(row.recording)
        if row.status == "ok":
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        batch.run(paths, out, root=root, on_row=stop_after_first, index=False)
    partial = _read_summary(out / "summary.csv")
    assert list(partial) == seen and partial[seen[-1]]["status"] == "ok"
    summary = batch.run(paths, out, root=root, index=False)
    status = {r.recording: r.status for r in summary.rows}
    assert status == {"bad": "failed", "day1/a": "skipped", "day2/b": "ok"}
    assert summary.count("skipped") == 1 and len(summary.failed) == 1


@pytest.mark.parametrize("kind", ["thread", "process"])
def test_pool_executors_match_serial(tmp_path, kind):
    root = _tree(tmp_path)
    paths = batch.find_recordings(root)
    serial = batch.run(paths, tmp_path / "serial", root=root, index=False)
    pool = cf.ThreadPoolExecutor(2) if kind == "thread" else cf.ProcessPoolExecutor(2)
    with pool:
        par = batch.run(
            paths, tmp_path / kind, executor=pool, root=root, max_pending=2, index=False
        )

    def key(s):
        return [(r.recording, r.status, r.message, r.subtasks, r.warnings, r.input_hash)
                for r in s.rows]  # fmt: skip

    assert key(par) == key(serial)
    assert [r.status for r in par.rows] == ["failed", "ok", "ok"]
    for name in ("day1/a", "day2/b"):
        a = json.loads((tmp_path / "serial" / name / "task.json").read_text())
        b = json.loads((tmp_path / kind / name / "task.json").read_text())
        assert a["subtasks"] == b["subtasks"] and a["warnings"] == b["warnings"]


def test_dask_local_cluster(tmp_path):
    pytest.importorskip("distributed")
    root = _tree(tmp_path)
    paths = batch.find_recordings(root)
    with batch.dask_executor(local_workers=2) as executor:
        client = executor._client
        assert len(client.scheduler_info()["workers"]) == 2
        summary = batch.run(paths, tmp_path / "out", executor=executor, root=root, index=False)
        again = batch.run(paths, tmp_path / "out", executor=executor, root=root, index=False)
        # The command line on an existing scheduler: the same cluster, through its address.
        address = client.scheduler.address
        assert (
            main(["batch", "--no-index", str(root), "-o", str(tmp_path / "cli"), "--dask", address])
            == 2
        )
    assert client.status == "closed"
    assert [(r.recording, r.status) for r in summary.rows] == [
        ("bad", "failed"), ("day1/a", "ok"), ("day2/b", "ok")
    ]  # fmt: skip
    assert "glove.csv" in summary.rows[0].message
    assert [r.status for r in again.rows] == ["failed", "skipped", "skipped"]
    assert (tmp_path / "out" / "day2/b" / "task.json").is_file()
    cli_rows = _read_summary(tmp_path / "cli" / "summary.csv")
    assert [r["status"] for r in cli_rows.values()] == ["failed", "ok", "ok"]


def test_dask_missing_gives_install_hint(tmp_path, monkeypatch, capsys):
    make_bundle(tmp_path / "root" / "a")
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` fails
    for flags in (["--dask-local", "2"], ["--dask", "tcp://127.0.0.1:8786"]):
        code = main(["batch", str(tmp_path / "root"), "-o", str(tmp_path / "o"), *flags])
        assert code == 2
        err = capsys.readouterr().err
        assert "need dask.distributed" in err and "pip install 'grasptrace[dask]'" in err
    assert not (tmp_path / "o").exists()


def test_progress_bar_on_a_terminal_only(tmp_path):
    root = _tree(tmp_path)
    paths = batch.find_recordings(root)
    tty = _Tty()
    batch.run(paths, tmp_path / "o1", root=root, quiet=False, stream=tty, index=False)
    text = tty.getvalue()
    frames = [f.strip() for f in text.split("\r") if f.strip()]
    assert frames[-1].startswith("[" + "#" * 24 + "] 3/3  2 ok, 1 failed, 0 skipped")
    assert frames[-1].endswith("done") and text.endswith("\n")
    assert any(" left" in f for f in frames[1:-1])  # a time-left estimate once one has run
    plain = io.StringIO()
    batch.run(paths, tmp_path / "o2", root=root, quiet=False, stream=plain, index=False)
    assert plain.getvalue() == ""
    quiet = _Tty()
    batch.run(paths, tmp_path / "o3", root=root, quiet=True, stream=quiet, index=False)
    assert quiet.getvalue() == ""


def test_index_page_through_the_report_module(tmp_path, monkeypatch):
    root = _tree(tmp_path)
    paths = batch.find_recordings(root)
    calls = []

    def write_index(out, *, quiet):
        calls.append((out, quiet))
        (out / "index.html").write_text("<html></html>")
        return out / "index.html"

    import grasptrace.report

    monkeypatch.setattr(grasptrace.report, "write_index", write_index)
    summary = batch.run(paths, tmp_path / "out", root=root)
    assert calls == [(tmp_path / "out", True)]  # once, at the end, quietly
    assert summary.index == tmp_path / "out" / "index.html" and summary.notes == ()
    calls.clear()
    batch.run(paths, tmp_path / "out", root=root, index=False)
    assert calls == []

    monkeypatch.delattr(grasptrace.report, "write_index")
    summary = batch.run(paths, tmp_path / "out2", root=root)
    assert summary.index is None
    assert summary.notes == ("no index page: grasptrace.report.write_index is not available",)

    def broken(out, *, quiet):
        raise ValueError("bad page")

    monkeypatch.setattr(grasptrace.report, "write_index", broken, raising=False)
    summary = batch.run(paths, tmp_path / "out3", root=root)
    assert re.fullmatch(r"no index page: internal error: ValueError: bad page \(at .*\)",
                        summary.notes[0])  # fmt: skip
    assert _read_summary(tmp_path / "out3" / "summary.csv")["day1/a"]["status"] == "ok"


def test_real_report_and_index(tmp_path):
    rec = make_bundle(tmp_path / "r" / "a")
    summary = batch.run([rec], tmp_path / "out")
    assert [(r.status, r.message) for r in summary.rows] == [("ok", "")]
    assert (tmp_path / "out" / "a" / "report.html").is_file()
    assert summary.index == tmp_path / "out" / "index.html" and summary.notes == ()
    assert "a/report.html" in summary.index.read_text()


def test_run_rejects_bad_requests(tmp_path):
    a = make_bundle(tmp_path / "x" / "a")
    with pytest.raises(batch.GrasptraceError, match="does not lie under the root"):
        batch.run([a], tmp_path / "out", root=tmp_path / "elsewhere")
    with pytest.raises(batch.GrasptraceError, match="no recording bundles given"):
        batch.run([], tmp_path / "out")
    with pytest.raises(batch.GrasptraceError, match="would share the output"):
        batch.run([a, a], tmp_path / "out")


def test_a_dying_worker_is_a_failed_row(tmp_path, monkeypatch):
    import multiprocessing
    import os

    import grasptrace.pipeline

    root = _tree(tmp_path)
    real = grasptrace.pipeline.analyze_to_folder

    def crash(rec, out, **kw):
        if rec.endswith("day1/a"):
            os._exit(3)  # the worker process dies (as on a segfault or the OOM killer)
        return real(rec, out, **kw)

    monkeypatch.setattr(grasptrace.pipeline, "analyze_to_folder", crash)
    paths = batch.find_recordings(root)
    # fork: the workers inherit the patched function
    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork")) as pool:
        summary = batch.run(paths, tmp_path / "out", executor=pool, root=root, max_pending=1)
    rows = {r.recording: r for r in summary.rows}
    assert rows["bad"].status == "failed" and "glove.csv" in rows["bad"].message
    assert rows["day1/a"].status == "failed" and rows["day1/a"].seconds is None
    assert rows["day1/a"].message.startswith("internal error: the worker failed: BrokenProcessPool")
    # The pool is broken from then on: what was left is failed too, never lost; a rerun resumes.
    assert rows["day2/b"].status == "failed"
    monkeypatch.setattr(grasptrace.pipeline, "analyze_to_folder", real)
    again = batch.run(paths, tmp_path / "out", root=root, index=False)
    assert {r.recording: r.status for r in again.rows}["day2/b"] == "ok"
