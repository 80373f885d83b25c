"""Many recordings at once: ``grasptrace batch`` and :func:`run`.

Every recording bundle under a root folder (a folder holding ``recording.toml``) is analyzed by
:func:`grasptrace.pipeline.analyze_to_folder` on an executor, into one output folder per
recording under ``OUT`` that mirrors the bundle's path relative to the root. ``OUT/summary.csv``
lists every recording with its status (``ok``, ``failed`` or ``skipped``), message, number of
subtasks, recognized grasps and warnings, and the seconds it took. At the end the client
writes the index page ``OUT/index.html`` over the recordings' reports
(:func:`grasptrace.report.write_index`).

Skip-if-done: beside the analysis outputs, each output folder holds ``batch.json``, a stamp
with the SHA-256 of the recording's inputs (every file of the bundle, with its relative path)
and of the analysis parameters (:func:`grasptrace.config.config_to_dict`). A recording whose
output folder carries a stamp with the same hash is skipped, so a run that was interrupted
only does what is left when started again. Failed recordings get no stamp and are tried
again.

The same code runs on any :class:`concurrent.futures.Executor`: in this process (serial), a
:class:`~concurrent.futures.ProcessPoolExecutor`, a
:class:`~concurrent.futures.ThreadPoolExecutor`, or a ``dask.distributed`` cluster through
``Client.get_executor()``. Workers read the recordings from and write the outputs to the
paths the client gives them: on a cluster, the root and the output folder must be on a file
system every worker shares with the client, at the same paths (no files are transferred).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import csv
import datetime
import hashlib
import importlib
import io
import json
import logging
import os
import pathlib
import resource
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

from grasptrace import __version__
from grasptrace.config import Config, config_to_dict, load_config
from grasptrace.errors import GrasptraceError
from grasptrace.output import write_text_atomic

__all__ = [
    "STATUSES",
    "SUMMARY_COLUMNS",
    "BatchRow",
    "BatchSummary",
    "ProgressBar",
    "SerialExecutor",
    "find_recordings",
    "input_hash",
    "run",
    "dask_executor",
    "add_cli",
]

#: The status of a recording in the summary.
STATUSES = ("ok", "failed", "skipped")
#: Columns of ``summary.csv``, in order.
SUMMARY_COLUMNS = (
    "recording", "status", "message", "subtasks", "grasps", "warnings", "seconds",
    "cpu_seconds", "input_hash", "worker_peak_mb",
)  # fmt: skip
#: Name of the skip-if-done stamp inside each output folder.
STAMP_NAME = "batch.json"
STAMP_FORMAT = "grasptrace-batch-stamp/1"
_HASH_CHUNK = 1 << 20


@dataclass(frozen=True)
class BatchRow:
    """One recording's line of the summary.

    Attributes
    ----------
    recording : str
        The bundle's path relative to the root (POSIX separators); also its output folder
        relative to the batch output folder.
    status : str
        ``"ok"`` (analyzed now), ``"failed"`` or ``"skipped"`` (an up-to-date output exists).
    message : str
        Why it failed (the error's message; ``"internal error: ..."`` for a bug), or a short
        note (why it was skipped).
    subtasks : int or None
        Subtasks found (None when failed).
    grasps : int or None
        Subtasks whose grasp is a taxonomy leaf (a power or precision grasp, not ``none`` or
        ``unknown``); None when failed.
    warnings : int or None
        Warnings of the analysis (None when failed).
    seconds : float or None
        Wall-clock time spent on the recording by its worker (hashing included), s; None when
        the worker was lost.
    cpu_seconds : float or None
        CPU time of the worker process during the recording, s (all its threads: on a thread
        pool, the other recordings' too).
    input_hash : str
        SHA-256 (hex) of the inputs and parameters; empty when it could not be computed.
    worker_peak_mb : float or None
        Peak resident memory of the worker process so far, MiB (None when unknown).
    """

    recording: str
    status: str
    message: str
    subtasks: int | None
    grasps: int | None
    warnings: int | None
    seconds: float | None
    cpu_seconds: float | None = None
    input_hash: str = ""
    worker_peak_mb: float | None = None

    def as_csv_row(self) -> list[str]:
        """The row's fields as text in :data:`SUMMARY_COLUMNS` order (empty for None)."""
        values = [getattr(self, c) for c in SUMMARY_COLUMNS]
        out = []
        for v in values:
            if v is None:
                out.append("")
            elif isinstance(v, float):
                out.append(f"{v:.3f}")
            else:
                out.append(str(v))
        return out


@dataclass(frozen=True)
class BatchSummary:
    """What :func:`run` did.

    Attributes
    ----------
    rows : tuple of BatchRow
        One per recording, sorted by relative path.
    output : pathlib.Path
        The batch output folder.
    summary_csv : pathlib.Path
        ``output / "summary.csv"``.
    index : pathlib.Path or None
        The index page, when :mod:`grasptrace.report` provides ``write_index``.
    seconds : float
        Wall-clock time of the whole batch, s.
    notes : tuple of str
        Things the run could not do (e.g. no index page), as sentences.
    """

    rows: tuple[BatchRow, ...]
    output: pathlib.Path
    summary_csv: pathlib.Path
    index: pathlib.Path | None
    seconds: float
    notes: tuple[str, ...] = field(default=())

    def count(self, status: str) -> int:
        """Number of rows with ``status``."""
        return sum(r.status == status for r in self.rows)

    @property
    def failed(self) -> tuple[BatchRow, ...]:
        """The failed rows."""
        return tuple(r for r in self.rows if r.status == "failed")

    def line(self) -> str:
        """One sentence for the terminal."""
        return (
            f"{len(self.rows)} recording(s): {self.count('ok')} analyzed, "
            f"{self.count('skipped')} skipped (up to date), {self.count('failed')} failed, "
            f"in {self.seconds:.1f} s; summary: {self.summary_csv}"
        )


# --------------------------------------------------------------------------------------------
# finding bundles and hashing them


def find_recordings(
    root: str | pathlib.Path, *, exclude: Iterable[str | pathlib.Path] = ()
) -> list[pathlib.Path]:
    """Every recording bundle under ``root``: folders holding ``recording.toml``.

    The search does not descend into a bundle (a bundle's subfolders belong to it), into hidden
    folders, or into the folders in ``exclude`` (the batch output, when it lies under the root).

    Parameters
    ----------
    root : path-like
        Folder to search; it may itself be a bundle.
    exclude : iterable of path-like
        Folders not searched.

    Returns
    -------
    list of pathlib.Path
        Absolute bundle folders, sorted.
    """
    root = pathlib.Path(root).absolute()
    if not root.is_dir():
        raise GrasptraceError(f"{root}: not a folder (expected a folder of recording bundles)")
    skip = {pathlib.Path(p).absolute() for p in exclude}
    found = []
    for here, dirs, files in os.walk(root, followlinks=False):
        path = pathlib.Path(here)
        if "recording.toml" in files:
            found.append(path)
            dirs[:] = []
            continue
        dirs[:] = [d for d in dirs if not d.startswith(".") and (path / d) not in skip]
    return sorted(found)


def input_hash(bundle: str | pathlib.Path, config: Config | None = None) -> str:
    """SHA-256 of a bundle's files and of the analysis parameters.

    Every regular file under the bundle folder counts, in sorted order of its relative path,
    with its path and size, so that renaming, adding or removing a file changes the hash.

    Parameters
    ----------
    bundle : path-like
        Bundle folder.
    config : Config, optional
        Analysis parameters (default: the defaults).

    Returns
    -------
    str
        64 hex digits.
    """
    bundle = pathlib.Path(bundle)
    config = config or Config()
    h = hashlib.sha256()
    params = json.dumps(config_to_dict(config), sort_keys=True, allow_nan=False)
    h.update(b"grasptrace-batch-params\0" + params.encode() + b"\0")
    files = sorted(
        (p for p in bundle.rglob("*") if p.is_file()), key=lambda p: p.relative_to(bundle).parts
    )
    for p in files:
        rel = p.relative_to(bundle).as_posix()
        try:
            size = p.stat().st_size
            h.update(f"file\0{rel}\0{size}\0".encode())
            with open(p, "rb") as f:
                while chunk := f.read(_HASH_CHUNK):
                    h.update(chunk)
        except OSError as exc:
            raise GrasptraceError(f"{p}: cannot read: {exc.strerror}") from None
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# the work of one recording (runs on a worker)


@dataclass(frozen=True)
class _Job:
    bundle: str  # absolute
    output: str  # absolute
    relative: str
    config: Config
    force: bool


def _peak_mb() -> float | None:
    try:
        kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    except (OSError, ValueError):  # pragma: no cover - platform without getrusage
        return None
    return kib / 1024.0 if sys.platform != "darwin" else kib / 1024.0**2


def _read_stamp(folder: pathlib.Path) -> dict | None:
    try:
        data = json.loads((folder / STAMP_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != STAMP_FORMAT:
        return None
    if not (folder / "task.json").is_file():
        return None
    return data


def _report_function(name: str):
    """``grasptrace.report.<name>``, or None when the report module does not offer it."""
    try:
        report = importlib.import_module("grasptrace.report")
    except ModuleNotFoundError as exc:
        if exc.name != "grasptrace.report":
            raise
        return None
    return getattr(report, name, None)


def _internal_error(exc: BaseException) -> str:
    """``internal error: <type>: <message> (at <file>:<line> in <function>)``."""
    text = f"internal error: {type(exc).__name__}: {exc}"
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        f = frames[-1]
        text += f" (at {pathlib.Path(f.filename).name}:{f.lineno} in {f.name})"
    return text


def _process_one(job: _Job) -> BatchRow:
    """Analyze one recording unless its output is up to date; never raises for bad input.

    Runs on a worker. A :class:`~grasptrace.errors.GrasptraceError` becomes a failed row with
    its message; any other exception a failed row ``"internal error: <type>: <message> (at
    <file>:<line> in <function>)"`` (where it was raised: a batch cannot be rerun with a
    debugger at hand).
    """
    from grasptrace.pipeline import analyze_to_folder

    t0, c0 = time.perf_counter(), time.process_time()
    out = pathlib.Path(job.output)

    def row(status, message, subtasks=None, grasps=None, warnings=None, digest=""):
        return BatchRow(job.relative, status, message, subtasks, grasps, warnings,
                        time.perf_counter() - t0, time.process_time() - c0, digest,
                        _peak_mb())  # fmt: skip

    digest = ""
    try:
        digest = input_hash(job.bundle, job.config)
        stamp = None if job.force else _read_stamp(out)
        if stamp is not None and stamp.get("input_hash") == digest:
            return row("skipped", f"up to date (analyzed {stamp.get('finished', '?')})",
                       stamp.get("subtasks"), stamp.get("grasps"), stamp.get("warnings"),
                       digest)  # fmt: skip
        result = analyze_to_folder(job.bundle, out, force=True, quiet=True, config=job.config)
        a = result.analysis
        n_sub = len(a.subtasks)
        n_grasp = sum(1 for s in a.subtasks if s.grasp_class is not None)
        n_warn = len(a.warnings)
        stamp = {
            "format": STAMP_FORMAT,
            "input_hash": digest,
            "recording": job.bundle,
            "grasptrace_version": __version__,
            "finished": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "seconds": time.perf_counter() - t0,
            "subtasks": n_sub,
            "grasps": n_grasp,
            "warnings": n_warn,
            "parameters": config_to_dict(job.config),
        }
        write_text_atomic(out / STAMP_NAME, json.dumps(stamp, indent=1, allow_nan=False) + "\n")
        return row("ok", "", n_sub, n_grasp, n_warn, digest)
    except GrasptraceError as exc:
        return row("failed", str(exc), digest=digest)
    except Exception as exc:  # a bug of ours must not stop the other recordings
        return row("failed", _internal_error(exc), digest=digest)


# --------------------------------------------------------------------------------------------
# executors and progress


class SerialExecutor(cf.Executor):
    """An executor that runs each call in this process when it is submitted."""

    _max_workers = 1

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:
            future.set_exception(exc)
        return future


def _fmt_duration(seconds: float) -> str:
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class ProgressBar:
    """A one-line progress bar on a terminal: counts, failures and the time left.

    Parameters
    ----------
    total : int
        Number of recordings.
    stream : file, optional
        Where to draw (default ``sys.stderr``); nothing is drawn unless it is a terminal.
    quiet : bool
        Draw nothing.
    width : int
        Characters of the bar itself.
    """

    def __init__(self, total: int, *, stream=None, quiet: bool = False, width: int = 24) -> None:
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = not quiet and bool(isatty and isatty())
        self.width = width
        self.t0 = time.perf_counter()
        self.counts = dict.fromkeys(STATUSES, 0)
        self._last_len = 0

    def update(self, row: BatchRow | None = None) -> None:
        """Count ``row`` (if given) and redraw."""
        if row is not None:
            self.counts[row.status] += 1
        if not self.enabled:
            return
        done = sum(self.counts.values())
        analyzed = self.counts["ok"] + self.counts["failed"]
        elapsed = time.perf_counter() - self.t0
        if done >= self.total:
            left = "done"
        elif analyzed:
            # Throughput so far (parallel workers included); skipped ones cost nothing.
            left = f"{_fmt_duration((self.total - done) * elapsed / analyzed)} left"
        else:
            left = "time left unknown"
        fill = int(self.width * done / max(self.total, 1))
        text = (
            f"[{'#' * fill}{'.' * (self.width - fill)}] {done}/{self.total}"
            f"  {self.counts['ok']} ok, {self.counts['failed']} failed,"
            f" {self.counts['skipped']} skipped  {_fmt_duration(elapsed)} elapsed, {left}"
        )
        pad = " " * max(self._last_len - len(text), 0)
        self._last_len = len(text)
        self.stream.write("\r" + text + pad)
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _capacity(executor: cf.Executor) -> int:
    """How many tasks the executor runs at once (a guess for foreign executors)."""
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return n
    client = getattr(executor, "_client", None)  # dask's ClientExecutor
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:  # the scheduler is unreachable: fall through
            pass
    return os.cpu_count() or 1


# --------------------------------------------------------------------------------------------
# the batch


def _write_summary(path: pathlib.Path, rows: Sequence[BatchRow]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for r in rows:
        w.writerow(r.as_csv_row())
    write_text_atomic(path, buf.getvalue())


def _write_index(out: pathlib.Path) -> tuple[pathlib.Path | None, str | None]:
    """The report's index page, when :mod:`grasptrace.report` offers ``write_index``."""
    write_index = _report_function("write_index")
    if write_index is None:
        return None, "no index page: grasptrace.report.write_index is not available"
    try:
        result = write_index(out, quiet=True)
    except GrasptraceError as exc:
        return None, f"no index page: {exc}"
    except Exception as exc:  # the batch's results are written; do not lose them to the index
        return None, f"no index page: {_internal_error(exc)}"
    return (pathlib.Path(result) if result is not None else None), None


def _relative(path: pathlib.Path, root: pathlib.Path) -> str:
    try:
        rel = path.relative_to(root)
    except ValueError:
        raise GrasptraceError(f"recording {path} does not lie under the root {root}") from None
    return rel.as_posix() if rel.parts else path.name


def run(
    paths: Iterable[str | pathlib.Path],
    out: str | pathlib.Path,
    *,
    executor: cf.Executor | None = None,
    config: Config | None = None,
    root: str | pathlib.Path | None = None,
    force: bool = False,
    index: bool = True,
    quiet: bool = True,
    stream=None,
    max_pending: int | None = None,
    on_row: Callable[[BatchRow], None] | None = None,
) -> BatchSummary:
    """Analyze many recording bundles on an executor; write one folder each and a summary.

    Parameters
    ----------
    paths : iterable of path-like
        Bundle folders.
    out : path-like
        Batch output folder: ``out/<path relative to root>/`` per recording (what
        :func:`~grasptrace.pipeline.analyze_to_folder` writes, with ``report.html``, and
        ``batch.json``), ``out/summary.csv`` and the index page.
    executor : concurrent.futures.Executor, optional
        Where the recordings are analyzed: a ProcessPoolExecutor, a ThreadPoolExecutor, dask's
        ``Client.get_executor()``, ... (default: one after the other in this process). It is
        not shut down. On a cluster, ``paths`` and ``out`` must be shared by the workers.
    config : Config, optional
        Analysis parameters (default: the defaults); part of the skip-if-done hash.
    root : path-like, optional
        The folder relative paths are taken from (default: the common parent of the bundles).
    force : bool
        Analyze every recording even when its output is up to date.
    index : bool
        Write the index page over the recordings' reports, ``out/index.html``, with
        :func:`grasptrace.report.write_index` when the report module offers it.
    quiet : bool
        No progress bar (it is drawn only on a terminal anyway).
    stream : file, optional
        Where the progress bar goes (default ``sys.stderr``).
    max_pending : int, optional
        Most tasks submitted and not finished at a time (default: 4 × the executor's workers),
        so that an interrupted run leaves little queued work behind.
    on_row : callable(BatchRow), optional
        Called in this process as each recording finishes.

    Returns
    -------
    BatchSummary
        Rows sorted by relative path. A recording that fails is a failed row; it never stops
        the others.

    Raises
    ------
    GrasptraceError
        No bundles, a bundle outside ``root``, or two bundles with the same output folder.
    """
    t_start = time.perf_counter()
    bundles = [pathlib.Path(p).absolute() for p in paths]
    if not bundles:
        raise GrasptraceError("no recording bundles given")
    if root is None:
        root = pathlib.Path(os.path.commonpath([str(b.parent) for b in bundles]))
    root = pathlib.Path(root).absolute()
    out = pathlib.Path(out).absolute()
    config = config or Config()
    jobs = []
    seen: dict[str, pathlib.Path] = {}
    for b in bundles:
        rel = _relative(b, root)
        if rel in seen:
            raise GrasptraceError(f"recordings {seen[rel]} and {b} would share the output {rel}")
        seen[rel] = b
        jobs.append(_Job(str(b), str(out / rel), rel, config, force))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GrasptraceError(f"cannot create the output folder {out}: {exc.strerror}") from None

    executor = executor if executor is not None else SerialExecutor()
    # A serial executor runs a task when it is submitted: one at a time, so that progress and
    # an interruption are seen between recordings.
    serial = isinstance(executor, SerialExecutor)
    window = max_pending or (1 if serial else 4 * _capacity(executor))
    bar = ProgressBar(len(jobs), stream=stream, quiet=quiet)
    rows: dict[str, BatchRow] = {}
    pending: dict[cf.Future, _Job] = {}
    queue = list(reversed(jobs))

    def lost(job: _Job, exc: BaseException) -> BatchRow:
        return BatchRow(job.relative, "failed",
                        f"internal error: the worker failed: {type(exc).__name__}: {exc}",
                        None, None, None, None)  # fmt: skip

    def record(job: _Job, row: BatchRow) -> None:
        rows[job.relative] = row
        bar.update(row)
        if on_row is not None:
            on_row(row)

    try:
        bar.update()
        while queue or pending:
            while queue and len(pending) < window:
                job = queue.pop()
                try:
                    pending[executor.submit(_process_one, job)] = job
                except Exception as exc:  # a broken executor (a worker died): fail, go on
                    record(job, lost(job, exc))
            if not pending:
                continue
            done, _ = cf.wait(list(pending), timeout=1.0, return_when=cf.FIRST_COMPLETED)
            for fut in done:
                job = pending.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # the executor lost the task (a worker died, ...)
                    row = lost(job, exc)
                record(job, row)
            if not done:
                bar.update()
    finally:
        for fut in pending:
            fut.cancel()
        bar.close()
        ordered = tuple(rows[k] for k in sorted(rows))
        _write_summary(out / "summary.csv", ordered)

    notes = []
    page = None
    if index and ordered:
        page, note = _write_index(out)
        if note:
            notes.append(note)
    return BatchSummary(ordered, out, out / "summary.csv", page,
                        time.perf_counter() - t_start, tuple(notes))  # fmt: skip


# --------------------------------------------------------------------------------------------
# dask


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise GrasptraceError(
            "--dask and --dask-local need dask.distributed, which is not installed; "
            "install it with: pip install 'grasptrace[dask]'"
        ) from None
    return distributed


@contextlib.contextmanager
def dask_executor(
    address: str | None = None, local_workers: int | None = None
) -> Iterator[cf.Executor]:
    """A dask ``ClientExecutor`` for :func:`run`; closes the client (and cluster) it opened.

    Parameters
    ----------
    address : str, optional
        Scheduler address (``tcp://HOST:8786``) of an existing cluster.
    local_workers : int, optional
        Start a ``LocalCluster`` of this many worker processes (one thread each) instead.

    Yields
    ------
    concurrent.futures.Executor
        ``Client.get_executor()``.

    Raises
    ------
    GrasptraceError
        dask.distributed is not installed (the message says what to install), the scheduler
        cannot be reached, or neither or both of the arguments are given.

    Notes
    -----
    The workers read the recordings and write the outputs themselves, at the paths the client
    gives them: those must be on a file system the workers share with the client.
    """
    if (address is None) == (local_workers is None):
        raise GrasptraceError("give exactly one of a scheduler address or local workers")
    if local_workers is not None and local_workers < 1:
        raise GrasptraceError(f"--dask-local expects at least 1 worker, found {local_workers}")
    distributed = _import_distributed()
    cluster = client = None
    try:
        if address is not None:
            try:
                client = distributed.Client(address, timeout="20s")
            except OSError as exc:  # includes TimeoutError: no scheduler there
                raise GrasptraceError(f"cannot reach the dask scheduler {address}: {exc}") from None
        else:
            cluster = distributed.LocalCluster(
                n_workers=local_workers, threads_per_worker=1, processes=True,
                dashboard_address=None, silence_logs=logging.ERROR,
            )  # fmt: skip
            client = distributed.Client(cluster)
        yield client.get_executor()
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------------------------
# command line


def _default_jobs() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _cmd_batch(args: argparse.Namespace) -> int:
    root = pathlib.Path(args.root)
    out = pathlib.Path(args.output)
    config = load_config(args.config)
    bundles = find_recordings(root, exclude=(out,))
    if not bundles:
        raise GrasptraceError(f"{root}: no recording bundle (a folder with recording.toml) found")
    common = dict(
        config=config, root=root, force=args.force, index=not args.no_index, quiet=args.quiet
    )
    if args.dask or args.dask_local is not None:
        with dask_executor(args.dask, args.dask_local) as executor:
            summary = run(bundles, out, executor=executor, **common)
    elif args.jobs is not None and args.jobs < 1:
        raise GrasptraceError(f"-j expects at least 1, found {args.jobs}")
    else:
        jobs = args.jobs or _default_jobs()
        if jobs == 1:
            summary = run(bundles, out, **common)
        else:
            executor = cf.ProcessPoolExecutor(max_workers=jobs)
            try:
                summary = run(bundles, out, executor=executor, **common)
            finally:
                executor.shutdown(wait=True, cancel_futures=True)
    print(summary.line())
    for note in summary.notes:
        print(f"note: {note}")
    failed = summary.failed
    for r in failed[:20]:
        print(f"  failed: {r.recording}: {r.message}", file=sys.stderr)
    if len(failed) > 20:
        print(f"  ... and {len(failed) - 20} more (see {summary.summary_csv})", file=sys.stderr)
    if any(r.message.startswith("internal error") for r in failed):
        return 1
    return 2 if failed else 0


def add_cli(subparsers) -> None:
    """Define the ``batch`` subcommand on ``subparsers`` (an argparse sub-parser action)."""
    p = subparsers.add_parser(
        "batch",
        help="analyze every recording bundle under a folder (process pool or dask)",
        description=(
            "Analyze every recording bundle (a folder with recording.toml) under ROOT into "
            "OUT/<path relative to ROOT>/, and write OUT/summary.csv (status ok, failed or "
            "skipped, message, subtasks, grasps, warnings, seconds) and the index page "
            "OUT/index.html over the recordings' reports. Recordings whose inputs "
            "and parameters are unchanged since their output was written are skipped, so an "
            "interrupted run can simply be started again; a failing recording never stops "
            "the others. With --dask/--dask-local the workers read ROOT and write OUT "
            "themselves: both must be on a file system shared with every worker, at the same "
            "paths. Exit code 0 when all succeeded, 2 when some recordings failed on bad "
            "input, 1 when some hit an internal error."
        ),
    )
    p.add_argument("root", metavar="ROOT", help="folder searched for recording bundles")
    p.add_argument("-o", "--output", metavar="OUT", required=True, help="batch output folder")
    where = p.add_mutually_exclusive_group()
    where.add_argument("-j", "--jobs", type=int, metavar="N",
                       help="worker processes (default: the CPUs available; 1 runs in this "
                       "process)")  # fmt: skip
    where.add_argument("--dask", metavar="ADDRESS",
                       help="submit to an existing dask.distributed scheduler, e.g. "
                       "tcp://HOST:8786 (needs pip install 'grasptrace[dask]')")  # fmt: skip
    where.add_argument("--dask-local", type=int, metavar="N",
                       help="start a local dask cluster of N worker processes")  # fmt: skip
    p.add_argument("--config", metavar="TOML", help="analysis parameters (TOML)")
    p.add_argument(
        "--force", action="store_true", help="analyze every recording, even up-to-date ones"
    )
    p.add_argument("--no-index", action="store_true", help="no index page OUT/index.html")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)
