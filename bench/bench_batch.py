"""Batch throughput: recordings per minute serial, with a 2-process pool and a 2-worker dask
LocalCluster, on the same simulated recordings, in one run (each recording: analysis, outputs
and its HTML report, as ``analyze_to_folder`` writes them); the overhead of dask against the
pool; and, from the measured per-recording cost, memory and output size, a plan for 10,000
recordings on a cluster.

Run as a plain script::

    .venv/bin/python bench/bench_batch.py            # 40 paper-cylinder recordings
    .venv/bin/python bench/bench_batch.py -n 8       # a quick look

The recordings are simulated once into ``--dir`` (default: a temporary folder) and reused when
the folder already holds them.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import math
import os
import pathlib
import platform
import statistics
import tempfile
import time


def _size(path: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def _simulate(folder: pathlib.Path, n: int, scenario: str) -> list[pathlib.Path]:
    from grasptrace import simulate

    paths = []
    t0 = time.perf_counter()
    for seed in range(n):
        p = folder / f"{scenario}-{seed:03d}"
        if not (p / "recording.toml").is_file():
            simulate.simulate(scenario, p, seed=seed, overwrite=True)
        paths.append(p)
    print(f"simulated/reused {n} {scenario} recordings in {time.perf_counter() - t0:.1f} s")
    return paths


def _timed(label, fn):
    t0 = time.perf_counter()
    summary = fn()
    wall = time.perf_counter() - t0
    ok, bad, skip = (summary.count(s) for s in ("ok", "failed", "skipped"))
    print(f"  {label:<28} {wall:7.1f} s  {60 * len(summary.rows) / wall:6.1f} rec/min"
          f"  ({ok} ok, {bad} failed, {skip} skipped)")  # fmt: skip
    return wall, summary


def main() -> None:
    from grasptrace import batch
    from grasptrace.pipeline import analyze_to_folder  # noqa: F401 - import cost outside timings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=40, help="number of recordings (default 40)")
    ap.add_argument("--scenario", default="paper-cylinder", help="simulator scenario")
    ap.add_argument("--dir", type=pathlib.Path, help="work folder (default: temporary)")
    args = ap.parse_args()

    work = args.dir or pathlib.Path(tempfile.mkdtemp(prefix="bench-batch-"))
    recs = _simulate(work / "recordings", args.n, args.scenario)
    root = work / "recordings"
    n = len(recs)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"work folder {work}")  # fmt: skip
    print("load average before: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"{n} recordings, analysis with the default parameters (force: every one analyzed)")

    t_serial, s_serial = _timed(
        "serial (-j 1)",
        lambda: batch.run(recs, work / "out-serial", root=root, force=True, index=False),
    )

    def pool():
        with cf.ProcessPoolExecutor(2) as ex:
            return batch.run(
                recs, work / "out-pool", executor=ex, root=root, force=True, index=False
            )

    t_pool, s_pool = _timed("process pool (-j 2)", pool)

    t0 = time.perf_counter()
    with batch.dask_executor(local_workers=2) as ex:
        t_start = time.perf_counter() - t0
        t_run, s_dask = _timed(
            "dask LocalCluster 2 (run)",
            lambda: batch.run(
                recs, work / "out-dask", executor=ex, root=root, force=True, index=False
            ),
        )
        t_skip, _ = _timed(
            "dask, all up to date",
            lambda: batch.run(recs, work / "out-dask", executor=ex, root=root, index=False),
        )
    t_dask = time.perf_counter() - t0
    print(f"  {'dask incl. start/stop':<28} {t_dask:7.1f} s  {60 * n / t_dask:6.1f} rec/min"
          f"  (cluster start {t_start:.1f} s)")  # fmt: skip
    t_skip_serial, _ = _timed(
        "serial, all up to date",
        lambda: batch.run(recs, work / "out-serial", root=root, index=False),
    )

    from grasptrace.report import write_index

    t0 = time.perf_counter()
    write_index(work / "out-serial", quiet=True)
    t_index = time.perf_counter() - t0
    print(f"  {'index page (client)':<28} {t_index:7.1f} s")

    print("load average after: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    ok = [r for r in s_serial.rows if r.status == "ok"]
    per = [r.seconds for r in ok]
    cpu = [r.cpu_seconds for r in ok]
    # dask workers are fresh processes (pool workers are forked from this one and share its
    # pages), so their peak resident memory is the honest figure per worker.
    peak = max(r.worker_peak_mb or 0.0 for r in s_dask.rows)
    peak_pool = max(r.worker_peak_mb or 0.0 for r in s_pool.rows)
    out_size = _size(work / "out-serial") / n
    in_size = sum(_size(p) for p in recs) / n
    csv_size = (work / "out-serial" / "summary.csv").stat().st_size / n
    mean, med, cpu_mean = statistics.fmean(per), statistics.median(per), statistics.fmean(cpu)
    p95 = sorted(per)[min(len(per) - 1, math.ceil(0.95 * len(per)) - 1)]
    print()
    print(f"per recording (serial): wall mean {mean:.2f} s, median {med:.2f} s, p95 {p95:.2f} s,"
          f" max {max(per):.2f} s; CPU mean {cpu_mean:.2f} s")  # fmt: skip
    print(f"worker peak resident memory: {peak:.0f} MiB (dask worker), {peak_pool:.0f} MiB"
          " (forked pool worker)")  # fmt: skip
    js = sum(p.stat().st_size for p in (work / "out-serial").rglob("plotly*.js")) / n
    print(f"input {in_size / 1e6:.2f} MB, output {out_size / 1e6:.3f} MB per recording, of which"
          f" {js / 1e6:.2f} MB is the report's copy of plotly.js")  # fmt: skip

    def idle(wall, summary):  # worker-slot time not spent inside a recording, per recording
        return (2 * wall - sum(r.seconds for r in summary.rows)) / n

    def inside(summary):
        return statistics.fmean(r.seconds for r in summary.rows)

    idle_pool, idle_dask = idle(t_pool, s_pool), idle(t_run, s_dask)
    print(f"speed-up vs serial: -j 2 {t_serial / t_pool:.2f}x, dask-local 2 {t_serial / t_run:.2f}x"
          f" (run only), {t_serial / t_dask:.2f}x (incl. cluster start/stop)")  # fmt: skip
    print(f"dask vs pool: wall {t_run / t_pool:.2f}x, {(t_run - t_pool) / n * 1000:+.0f} ms per"
          f" recording; mean time inside a recording {inside(s_pool):.2f} s (pool),"
          f" {inside(s_dask):.2f} s (dask), {mean:.2f} s (serial); idle worker-slot time per"
          f" recording {idle_pool * 1000:.0f} ms (pool), {idle_dask * 1000:.0f} ms (dask)"
          )  # fmt: skip
    print(f"skip check (hash of inputs + parameters): {t_skip_serial / n * 1000:.0f} ms per"
          f" recording serial, {t_skip / n * 1000:.0f} ms on dask")  # fmt: skip

    # ---- a plan for 10,000 recordings, from the figures above
    N = 10_000
    per_task = cpu_mean + max(idle_dask, 0.0)
    print()
    print(f"plan for {N:,} recordings: {cpu_mean:.2f} CPU-s per recording + {idle_dask:.2f} s"
          f" dask slot overhead = {per_task:.2f} s per worker slot:")  # fmt: skip
    for workers in (16, 64, 256):
        hours = N * per_task / workers / 3600
        print(f"  {workers:4d} workers (1 core, 1 thread each): {hours:6.2f} h")
    print(f"  CPU time {N * cpu_mean / 3600:.1f} core-hours; memory per worker: peak {peak:.0f} MiB"
          f" measured -> ask {max(1, math.ceil(2 * peak / 1024))} GiB (2x headroom)")  # fmt: skip
    print(f"  storage: inputs {N * in_size / 1e9:.1f} GB, outputs {N * out_size / 1e9:.2f} GB"
          f" (+ summary.csv {N * csv_size / 1e6:.1f} MB)")  # fmt: skip
    print(f"  (outputs {N * (out_size - js) / 1e9:.2f} GB with one shared plotly.js)")


if __name__ == "__main__":
    main()
