"""A fuzzing corpus of malformed recording bundles, made from valid ones (issue 8).

Every case copies a valid bundle, breaks one thing, and runs ``grasptrace validate`` and
``grasptrace analyze`` through :func:`grasptrace.cli.main`. A broken bundle must end with exit
code 2 and one line naming the file and the row or key; a valid but odd one with exit code 0
and a warning. Never an internal error (exit 1), never a traceback, never a write inside the
recording, and each command within a bounded time (an interval timer, not a timing assertion).

The cases are generated deterministically (fixed seeds); :func:`corpus_kinds` counts them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import pathlib
import shutil
import signal
import struct
import tomllib
import zlib
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np
import pytest
import trimesh
from bundle_factory import make_bundle, write_keypoint_bundle
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from grasptrace.cli import main
from grasptrace.csvio import read_numeric_csv
from grasptrace.errors import RecordingError
from grasptrace.hand import glove_to_keypoints_H
from grasptrace.io import load_recording
from grasptrace.schema import task_errors
from grasptrace.writer import (
    GloveStream,
    ObjectModel,
    PointCloudImage,
    TrackerStream,
    toml_dumps,
    write_recording,
)

CASE_TIMEOUT_S = 60.0  # per command; generous: a case normally takes milliseconds


class CaseTimeout(BaseException):  # not an Exception: main() must not swallow it
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    def on_alarm(signum, frame):
        raise CaseTimeout(f"command did not finish within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with (
        time_limit(CASE_TIMEOUT_S),
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def hashes(root: pathlib.Path) -> dict[str, str]:
    result = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            result[p.relative_to(root).as_posix()] = "-> " + os.readlink(p)
        elif p.is_file():
            result[p.relative_to(root).as_posix()] = hashlib.sha256(p.read_bytes()).hexdigest()
    return result


# ------------------------------------------------------------------------------- valid bundles


def build_factory(root: pathlib.Path) -> None:
    make_bundle(root)


def build_keypoints(root: pathlib.Path) -> None:
    t = np.arange(0, 1.5, 1 / 30)
    kp = glove_to_keypoints_H(np.zeros((t.size, 18))) + np.array([0.5, 0, 0.1])
    kp = kp + (0.05 * t)[:, None, None] * np.array([1.0, 0, 0])
    write_keypoint_bundle(root, kp, t)


def build_writer(root: pathlib.Path) -> None:
    """Raw 22-sensor glove, quaternion tracker in metres, PLY range images, a tracked box."""
    t = np.arange(0, 2, 0.01)
    values = 80 + 20 * (1 + np.sin(t))[:, None] * np.ones((1, 22))
    glove = GloveStream(t, values, 22, "raw", gain=np.full(22, 0.5), offset=np.full(22, 80.0))
    tq = np.arange(0.02, 2, 0.02)
    half = np.deg2rad(5 * tq) / 2
    q = np.column_stack([np.cos(half), 0 * tq, 0 * tq, np.sin(half)])
    pos = np.column_stack([0.3 + 0.05 * tq, 0 * tq, 0.2 + 0 * tq])
    tracker = TrackerStream(tq, pos, q, position_units="m", orientation="quaternion-wxyz")
    g = np.linspace(-0.3, 0.3, 40)
    plane = np.column_stack([*(a.ravel() for a in np.meshgrid(g, g)), np.zeros(g.size**2)])
    mesh = trimesh.creation.box((0.05, 0.04, 0.03))
    tk = np.array([0.0, 1.0, 2.0])
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[:, :3, 3] = [0.1, 0.0, 0.015]
    write_recording(
        root,
        glove=glove,
        tracker=tracker,
        range_images=[PointCloudImage("before", plane), PointCloudImage("after", plane)],
        objects=[ObjectModel("box", mesh, track=(tk, T))],
    )


def build_sim(root: pathlib.Path) -> None:
    from grasptrace.simulate import simulate

    simulate("paper-cylinder", root, seed=1)


BUILDERS = {"factory": build_factory, "kp": build_keypoints, "writer": build_writer,
            "sim": build_sim}  # fmt: skip


@pytest.fixture(scope="module")
def base_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("bases")
    built: dict[str, pathlib.Path] = {}

    def get(name: str) -> pathlib.Path:
        if name not in built:
            BUILDERS[name](root / name)
            built[name] = root / name
        return built[name]

    return get


# ------------------------------------------------------------------------------- the cases

Mutation = Callable[[pathlib.Path], Sequence[str] | None]


@dataclasses.dataclass(frozen=True)
class Case:
    """One malformed (or valid but odd) bundle.

    ``mutate(root)`` breaks the copied bundle and may return further fragments that the
    message must contain (e.g. the line it broke). ``expect`` fragments are always required
    (the file's name, the key). ``ok``: valid but odd, exit 0 with a warning holding ``warn``.
    """

    id: str
    kind: str
    base: str
    mutate: Mutation
    expect: tuple[str, ...] = ()
    ok: bool = False
    warn: str | None = None
    analyze: bool = True


def _lines(path: pathlib.Path) -> list[str]:
    return path.read_text().splitlines()


def _write_lines(path: pathlib.Path, lines: list[str]) -> None:
    path.write_text("\n".join(lines) + "\n")


def _row(lines: list[str]) -> int:
    """Index (into lines, 0 = header) of the data line the CSV mutations break."""
    return max(1, len(lines) // 2)


def _set_field(path: pathlib.Path, col: int, value: str, row: int | None = None) -> list[str]:
    lines = _lines(path)
    i = _row(lines) if row is None else row
    fields = lines[i].split(",")
    fields[col] = value
    lines[i] = ",".join(fields)
    _write_lines(path, lines)
    return [f"line {i + 1}"]


def _rng(tag: str) -> np.random.Generator:
    return np.random.default_rng(list(tag.encode()))


def csv_mutations(rel: str) -> dict[str, tuple[str, Mutation, bool]]:
    """CSV-level mutations of the file ``rel``: name -> (kind, mutate, valid_but_odd)."""

    def f(root):
        return root / rel

    def trunc_mid_row(root):
        p = f(root)
        data = p.read_bytes()
        lines = data.split(b"\n")
        i = _row(lines)
        start = sum(len(x) + 1 for x in lines[:i])
        cut = start + lines[i].index(b",") + 2  # inside the second field
        p.write_bytes(data[:cut])
        return [f"line {i + 1}", "fields, found 2"]

    def trunc_header_only(root):
        _write_lines(f(root), _lines(f(root))[:1])
        return ["no samples"]

    def trunc_mid_header(root):
        p = f(root)
        header = _lines(p)[0]
        p.write_text(header[: len(header) // 2])
        return ["line 1"]

    def empty(root):
        f(root).write_bytes(b"")
        return ["empty"]

    def blank(root):
        f(root).write_text("\n \n\t\n")
        return ["empty"]

    def garbage_all(root):
        f(root).write_bytes(_rng(rel + "all").integers(0, 256, 4000, dtype=np.uint8).tobytes())

    def garbage_block(root):
        p = f(root)
        data = bytearray(p.read_bytes())
        mid = len(data) // 2
        data[mid : mid + 64] = _rng(rel + "blk").integers(1, 256, 64, dtype=np.uint8).tobytes()
        p.write_bytes(bytes(data))

    def high_bytes(root):  # not UTF-8, no NUL
        p = f(root)
        lines = p.read_bytes().split(b"\n")
        i = _row(lines)
        lines[i] = lines[i][:4] + b"\xff\xfe\xc3" + lines[i][4:]
        p.write_bytes(b"\n".join(lines))
        return [f"line {i + 1}"]

    def nul_byte(root):
        p = f(root)
        data = p.read_bytes()
        p.write_bytes(data[:50] + b"\x00" + data[50:])
        line = data.count(b"\n", 0, 50) + 1
        return ["binary", f"line {line}"]

    def utf16(root):
        p = f(root)
        p.write_bytes(p.read_text().encode("utf-16"))
        return ["binary"]

    def extra_field(root):
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        lines[i] += ",1.5"
        _write_lines(p, lines)
        return [f"line {i + 1}", "fields"]

    def missing_field(root):
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        lines[i] = lines[i].rsplit(",", 1)[0]
        _write_lines(p, lines)
        return [f"line {i + 1}", "fields"]

    def header(change):
        def m(root):
            p = f(root)
            lines = _lines(p)
            cols = lines[0].split(",")
            change(cols)
            lines[0] = ",".join(cols)
            _write_lines(p, lines)
            return ["line 1"]

        return m

    def swap_columns(root):
        p = f(root)
        lines = _lines(p)
        rows = [ln.split(",") for ln in lines]
        for r in rows:
            r[1], r[2] = r[2], r[1]
        _write_lines(p, [",".join(r) for r in rows])
        return ["line 1", "column 2"]

    def swap_rows(root):
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        lines[i], lines[i + 1] = lines[i + 1], lines[i]
        _write_lines(p, lines)
        return [f"line {i + 2}", "backwards"]

    def dup_row(root):
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        lines.insert(i, lines[i])
        _write_lines(p, lines)
        return [f"line {i + 2}", "repeated"]

    def dup_time(root):
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        fields = lines[i + 1].split(",")
        fields[0] = lines[i].split(",")[0]
        lines[i + 1] = ",".join(fields)
        _write_lines(p, lines)
        return [f"line {i + 2}", "repeated"]

    def last_time_zero(root):
        p = f(root)
        lines = _lines(p)
        fields = lines[-1].split(",")
        fields[0] = "-1"
        lines[-1] = ",".join(fields)
        _write_lines(p, lines)
        return [f"line {len(lines)}", "backwards"]

    def one_row(root):
        _write_lines(f(root), _lines(f(root))[:2])

    def two_rows_only_t(root):
        p = f(root)
        lines = _lines(p)
        n = len(lines[0].split(","))
        _write_lines(p, [lines[0]] + [ln.split(",")[0] + "," * (n - 1) for ln in lines[1:]])

    def nan_run(root):  # valid: a long run of missing values is a reported gap
        p = f(root)
        lines = _lines(p)
        n = len(lines[0].split(","))
        a = len(lines) // 3
        for i in range(a, a + len(lines) // 3):
            lines[i] = lines[i].split(",")[0] + "," * (n - 1)
        _write_lines(p, lines)

    def short_nan_run(root):  # valid: two rows with a missing field are dropped
        p = f(root)
        lines = _lines(p)
        i = _row(lines)
        for k in (i, i + 1):
            fields = lines[k].split(",")
            fields[1] = ""
            lines[k] = ",".join(fields)
        _write_lines(p, lines)

    def crlf(root):
        p = f(root)
        p.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))

    def bom_and_spaces(root):
        p = f(root)
        text = p.read_text().replace(",", " , ")
        p.write_bytes(b"\xef\xbb\xbf" + text.encode() + b"\n\n\n")

    def time_shift(root):  # this stream's clock starts 1000 s late: no overlap
        p = f(root)
        lines = _lines(p)
        for i in range(1, len(lines)):
            fields = lines[i].split(",")
            fields[0] = repr(float(fields[0]) + 1000.0)
            lines[i] = ",".join(fields)
        _write_lines(p, lines)
        return ["overlap"]

    def dense_time(root):  # a nanosecond clock mistaken for seconds... the other way round
        p = f(root)
        lines = _lines(p)
        for i in range(1, len(lines)):
            fields = lines[i].split(",")
            fields[0] = repr(1e-9 * i)
            lines[i] = ",".join(fields)
        _write_lines(p, lines)

    def huge_time(root):
        p = f(root)
        lines = _lines(p)
        for i in range(1, len(lines)):
            fields = lines[i].split(",")
            fields[0] = repr(1e17 + float(fields[0]))
            lines[i] = ",".join(fields)
        _write_lines(p, lines)

    def long_field(root):
        return _set_field(f(root), 1, "1" * 400_000)

    def quoted(root):
        return _set_field(f(root), 1, '"1.0"')

    def tabs(root):
        p = f(root)
        p.write_text(p.read_text().replace(",", "\t"))
        return ["line 1"]

    def semicolons(root):
        p = f(root)
        p.write_text(p.read_text().replace(",", ";"))
        return ["line 1"]

    def field(value: str, col: int = 1, more: Sequence[str] = ()):
        def m(root):
            return _set_field(f(root), col, value) + list(more)

        return m

    M = {
        "truncated-mid-row": ("truncated", trunc_mid_row, False),
        "truncated-to-header": ("zero-length stream", trunc_header_only, False),
        "truncated-mid-header": ("truncated", trunc_mid_header, False),
        "empty-file": ("empty file", empty, False),
        "blank-file": ("empty file", blank, False),
        "garbage-whole": ("binary garbage", garbage_all, False),
        "garbage-block": ("binary garbage", garbage_block, False),
        "not-utf8": ("binary garbage", high_bytes, False),
        "nul-byte": ("binary garbage", nul_byte, False),
        "utf16": ("binary garbage", utf16, False),
        "extra-field": ("wrong column count", extra_field, False),
        "missing-field": ("wrong column count", missing_field, False),
        "header-extra-column": ("wrong column count", header(lambda c: c.append("extra")), False),
        "header-missing-column": ("wrong column count", header(lambda c: c.pop()), False),
        "header-renamed": ("wrong column name", header(lambda c: c.__setitem__(1, "foo")), False),
        "header-upper-t": ("wrong column name", header(lambda c: c.__setitem__(0, "T")), False),
        "columns-swapped": ("wrong column order", swap_columns, False),
        "nan-literal": ("NaN/inf", field("nan", more=("non-finite",)), False),
        "inf-literal": ("NaN/inf", field("inf", more=("non-finite",)), False),
        "neg-infinity": ("NaN/inf", field("-Infinity", 2, more=("non-finite",)), False),
        "nan-time": ("NaN/inf", field("NaN", 0), False),
        "empty-time": ("NaN/inf", field("", 0, more=("time stamp is empty",)), False),
        "nan-run": ("NaN/inf run (valid)", nan_run, True),
        "short-nan-run": ("NaN/inf run (valid)", short_nan_run, True),
        "only-time-column": ("NaN/inf run", two_rows_only_t, False),
        "rows-swapped": ("non-monotonic time", swap_rows, False),
        "time-backwards": ("non-monotonic time", last_time_zero, False),
        "row-duplicated": ("duplicated time", dup_row, False),
        "time-duplicated": ("duplicated time", dup_time, False),
        "one-row": ("one-row stream", one_row, False),
        "giant-value": ("giant value", field("1e300", 1, more=("plausible",)), False),
        "giant-value-2": ("giant value", field("-3.5e15", 2, more=("plausible",)), False),
        "long-field": ("giant value", long_field, False),
        "word": ("not a number", field("abc", 1, more=("not a number",)), False),
        "decimal-comma": ("wrong column count", field("1,5", 2, more=("fields",)), False),
        "hex": ("not a number", field("0x1F", 1, more=("not a number",)), False),
        "underscore": ("not a number", field("1_000", 1), False),
        "exponent-only": ("not a number", field("1e", 1, more=("not a number",)), False),
        "quoted": ("not a number", quoted, False),
        "tab-separated": ("wrong delimiter", tabs, False),
        "semicolon-separated": ("wrong delimiter", semicolons, False),
        "crlf": ("line endings (valid)", crlf, True),
        "bom-spaces": ("line endings (valid)", bom_and_spaces, True),
        "clock-shifted": ("streams do not overlap", time_shift, False),
        "dense-time": ("absurd sample rate", dense_time, False),
        "huge-time": ("absurd time stamps", huge_time, False),
    }
    return M


# CSV files of each base, and which CSV mutations to apply there (valid-but-odd ones cost a
# whole analysis, so the simulated base gets only the breaking ones).
CSV_FILES = {
    "factory": ("glove.csv", "tracker.csv"),
    "kp": ("keypoints.csv",),
    "writer": ("glove.csv", "tracker.csv", "objects/box_track.csv"),
    "sim": ("glove.csv", "tracker.csv"),
}
# Mutations that cannot break a pose track the same way (a track is not a hand stream).
_TRACK_SKIP = {"clock-shifted", "dense-time", "one-row", "nan-run", "short-nan-run",
               "only-time-column"}  # fmt: skip


def toml_edit(change: Callable[[dict], None], expect: Sequence[str] = ()) -> Mutation:
    """Edit recording.toml structurally (parse, change, write back with the writer's dumper)."""

    def m(root):
        p = root / "recording.toml"
        meta = tomllib.loads(p.read_text())
        change(meta)
        p.write_text(toml_dumps(meta))
        return list(expect)

    return m


def toml_text(old: str | None, new: str, expect: Sequence[str] = ()) -> Mutation:
    """Edit recording.toml as text: replace ``old`` (which must be there) or append ``new``."""

    def m(root):
        p = root / "recording.toml"
        text = p.read_text()
        if old is None:
            text += new
        else:
            assert old in text, old
            text = text.replace(old, new, 1)
        p.write_text(text)
        return list(expect)

    return m


def _set(path: str, value) -> Callable[[dict], None]:
    def change(meta):
        node = meta
        parts = path.split(".")
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        node[parts[-1]] = value

    return change


def _del(path: str) -> Callable[[dict], None]:
    def change(meta):
        node = meta
        parts = path.split(".")
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        del node[parts[-1]]

    return change


def write_file(rel: str, data: bytes | Callable[[], bytes]) -> Mutation:
    def m(root):
        p = root / rel
        p.write_bytes(data() if callable(data) else data)

    return m


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def claimed_png(width: int, height: int, bit_depth: int = 16) -> bytes:
    """A PNG whose header claims a huge image, followed by a tiny (wrong) data stream."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 64)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", idat)
            + png_chunk(b"IEND", b""))  # fmt: skip


def png_of(array: np.ndarray, mode: str | None = None) -> Callable[[], bytes]:
    def make():
        buf = io.BytesIO()
        img = Image.fromarray(array) if mode is None else Image.fromarray(array).convert(mode)
        img.save(buf, format="PNG")
        return buf.getvalue()

    return make


def jpeg_bytes() -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((48, 64), 100, dtype=np.uint8)).save(buf, format="JPEG")
    return buf.getvalue()


def truncate(rel: str, fraction: float) -> Mutation:
    def m(root):
        p = root / rel
        data = p.read_bytes()
        p.write_bytes(data[: int(len(data) * fraction)])

    return m


def ply_text(header_elements: str, body: str = "") -> bytes:
    return f"ply\nformat ascii 1.0\n{header_elements}end_header\n{body}".encode()


VERTS = "element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
FACES = "element face {n}\nproperty list uchar int vertex_indices\n"


def mesh_ply(mesh: trimesh.Trimesh) -> bytes:
    return trimesh.exchange.ply.export_ply(mesh, encoding="ascii")


def open_box() -> bytes:
    box = trimesh.creation.box((0.05, 0.04, 0.03))
    return mesh_ply(trimesh.Trimesh(box.vertices, box.faces[:-2], process=False))


def degenerate_mesh() -> bytes:
    v = np.array([[0, 0, 0], [1e-3, 0, 0], [2e-3, 0, 0], [3e-3, 0, 0]], dtype=float)
    f = np.array([[0, 1, 2], [1, 2, 3], [0, 2, 3]])
    return ply_text(VERTS.format(n=4) + FACES.format(n=3),
                    "".join(f"{a} {b} {c}\n" for a, b, c in v)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in f))  # fmt: skip


def nan_mesh() -> bytes:
    text = mesh_ply(trimesh.creation.box((0.05, 0.04, 0.03))).decode()
    head, body = text.split("end_header\n")
    body_lines = body.splitlines()
    body_lines[0] = "nan nan nan"
    return (head + "end_header\n" + "\n".join(body_lines) + "\n").encode()


def symlink(rel: str, target: str, *, remove: bool = True) -> Mutation:
    def m(root):
        p = root / rel
        if remove and (p.exists() or p.is_symlink()):
            p.unlink()
        os.symlink(target, p)

    return m


def outside_file(rel_link: str) -> Mutation:
    """Point a bundle file at a (readable, valid) copy outside the bundle via a symlink."""

    def m(root):
        outside = root.parent / f"outside-{root.name}"
        outside.mkdir(exist_ok=True)
        shutil.copy(root / rel_link, outside / "x.csv")
        (root / rel_link).unlink()
        os.symlink(outside / "x.csv", root / rel_link)
        return ["outside the bundle"]

    return m


def _fragments(result) -> list[str]:
    """What a mutation returned, as message fragments (lambdas may return anything else)."""
    return list(result) if isinstance(result, list) else []


def _chain(*ms: Mutation) -> Mutation:
    def m(root):
        out: list[str] = []
        for x in ms:
            out += _fragments(x(root))
        return out

    return m


def _fifo(rel: str) -> Mutation:
    def m(root):
        (root / rel).unlink()
        os.mkfifo(root / rel)
        return ["regular file"]

    return m


def bundle_cases() -> list[Case]:
    """Hand-made cases on recording.toml, images, point clouds, meshes and paths."""
    C: list[Case] = []

    def add(id, kind, mutate, expect=(), base="factory", ok=False, warn=None, analyze=True):
        C.append(Case(f"{base}:{id}", kind, base, mutate, tuple(expect), ok, warn, analyze))

    T = "recording.toml"
    # --- TOML syntax
    add("toml-unclosed-string", "TOML syntax", toml_text('hand = "right"', 'hand = "right'),
        [T, "TOML syntax error", "line 2"])  # fmt: skip
    add("toml-missing-equals", "TOML syntax", toml_text("sensors = 18", "sensors 18"),
        [T, "TOML syntax error"])  # fmt: skip
    add("toml-duplicate-key", "TOML syntax",
        toml_text("sensors = 18", "sensors = 18\nsensors = 22"),
        [T, "TOML syntax error"])  # fmt: skip
    add("toml-unclosed-array", "TOML syntax",
        toml_text("T_world_source = [[1,0,0,0.1],", "T_world_source = [[1,0,0,0.1"),
        [T, "TOML syntax error"])  # fmt: skip
    add("toml-duplicate-table", "TOML syntax", toml_text(None, '\n[glove]\nfile = "x.csv"\n'),
        [T, "TOML syntax error"])  # fmt: skip
    add("toml-truncated", "TOML syntax", truncate(T, 0.41), [T])
    add(
        "toml-garbage",
        "TOML syntax",
        write_file(T, lambda: _rng("toml").integers(0, 256, 2000, dtype=np.uint8).tobytes()),
        [T],
    )
    add("toml-latin1", "TOML syntax",
        lambda r: (r / T).write_bytes((r / T).read_bytes().replace(b"test bundle", b"caf\xe9")),
        [T, "UTF-8"])  # fmt: skip
    add("toml-empty", "TOML type", write_file(T, b""), [T, "'format'", "missing"])
    add("toml-huge", "TOML syntax", write_file(T, b"# x\n" * 300_000), [T, "1 MiB"])
    add(
        "toml-bom",
        "TOML syntax (valid)",
        lambda r: (r / T).write_bytes(b"\xef\xbb\xbf" + (r / T).read_bytes()),
        ok=True,
    )
    # --- TOML types and values
    vals = [
        ("format-int", "format", 1, "'format'"),
        ("hand-both", "hand", "both", "'hand'"),
        ("hand-int", "hand", 3, "'hand'"),
        ("description-int", "description", 5, "'description'"),
        ("subject-int", "subject", 5, "'subject'"),
        ("hand-length-string", "subject.hand_length", "big", "'subject.hand_length'"),
        ("hand-length-negative", "subject.hand_length", -0.19, "'subject.hand_length'"),
        ("hand-length-cm", "subject.hand_length", 19.0, "'subject.hand_length'"),
        ("hand-breadth-bool", "subject.hand_breadth", True, "'subject.hand_breadth'"),
        ("glove-not-table", "glove", "glove.csv", "'glove'"),
        ("sensors-string", "glove.sensors", "18", "'glove.sensors'"),
        ("sensors-19", "glove.sensors", 19, "'glove.sensors'"),
        ("sensors-float", "glove.sensors", 18.0, "'glove.sensors'"),
        ("sensors-bool", "glove.sensors", True, "'glove.sensors'"),
        ("sensors-22-for-18-file", "glove.sensors", 22, "glove.csv"),
        ("units-int", "glove.units", 5, "'glove.units'"),
        ("tracker-not-table", "tracker", [1, 2], "'tracker'"),
        ("orientation-euler", "tracker.orientation", "euler-xyz", "'tracker.orientation'"),
        (
            "orientation-quaternion-for-aer-file",
            "tracker.orientation",
            "quaternion-wxyz",
            "tracker.csv",
        ),
        (
            "T-3x3",
            "tracker.T_world_source",
            [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "'tracker.T_world_source'",
        ),
        ("T-strings", "tracker.T_world_source", [["a"] * 4] * 4, "'tracker.T_world_source'"),
        ("T-flat", "tracker.T_world_source", [1, 0, 0, 0] * 4, "'tracker.T_world_source'"),
        (
            "T-scaled",
            "tracker.T_world_source",
            [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]],
            "'tracker.T_world_source'",
        ),
        (
            "T-mirror",
            "tracker.T_sensor_hand",
            [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "'tracker.T_sensor_hand'",
        ),
        (
            "T-last-row",
            "tracker.T_sensor_hand",
            [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]],
            "'tracker.T_sensor_hand'",
        ),
        (
            "T-ragged",
            "tracker.T_sensor_hand",
            [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "'tracker.T_sensor_hand'",
        ),
        ("range-not-array", "range", "before.png", "'range'"),
        ("range-role", "range.0.role", "during", "'range[0].role'"),
        ("range-kind", "range.0.kind", "depth-jpg", "'range[0].kind'"),
        ("depth-scale-zero", "range.0.depth_scale", 0.0, "'range[0].depth_scale'"),
        ("depth-scale-negative", "range.0.depth_scale", -0.001, "'range[0].depth_scale'"),
        ("depth-scale-string", "range.0.depth_scale", "0.001", "'range[0].depth_scale'"),
        ("intrinsics-not-table", "range.0.intrinsics", [50.0, 50.0], "'range[0].intrinsics'"),
        ("fx-zero", "range.0.intrinsics.fx", 0.0, "'range[0].intrinsics.fx'"),
        ("width-string", "range.0.intrinsics.width", "64", "'range[0].intrinsics.width'"),
        ("width-negative", "range.0.intrinsics.width", -64, "'range[0].intrinsics.width'"),
        ("width-float", "range.0.intrinsics.width", 64.0, "'range[0].intrinsics.width'"),
        ("image-wide-claimed", "range.0.intrinsics.width", 100_000, "range/before.png"),
        ("intrinsics-mismatch", "range.0.intrinsics.height", 50, "range/before.png"),
        ("range-T-bad", "range.0.T_world_camera", [[1, 0, 0, 0]] * 4, "'range[0].T_world_camera'"),
        ("objects-not-array", "objects", "box", "'objects'"),
        ("object-name-empty", "objects.0.name", "", "'objects[0].name'"),
        ("object-name-int", "objects.0.name", 7, "'objects[0].name'"),
        ("object-units-typo", "objects.0.units", "mmm", "'objects[0].units'"),
        ("object-units-upper", "objects.0.units", "M", "'objects[0].units'"),
        ("file-int", "glove.file", 5, "'glove.file'"),
        ("file-list", "tracker.file", ["tracker.csv"], "'tracker.file'"),
        ("file-empty-string", "glove.file", "", "'glove.file'"),
        ("file-blank", "glove.file", "   ", "'glove.file'"),
        ("file-missing", "glove.file", "gloves.csv", "gloves.csv"),
        ("file-is-directory", "glove.file", "range", "regular file"),
        ("file-nul", "glove.file", "glo\x00ve.csv", "'glove.file'"),
        ("file-too-long", "glove.file", "x" * 5000 + ".csv", "'glove.file'"),
        ("path-dotdot", "glove.file", "../glove.csv", "leaves the bundle"),
        (
            "path-dotdot-deep",
            "objects.0.file",
            "objects/../../objects/box.ply",
            "leaves the bundle",
        ),
        ("path-absolute", "glove.file", "/etc/passwd", "absolute"),
        ("path-windows", "glove.file", "C:\\glove.csv", "absolute"),
        ("path-backslash-dotdot", "glove.file", "..\\glove.csv", "leaves the bundle"),
        ("path-dev-zero", "glove.file", "/dev/zero", "absolute"),
    ]
    for id, key, value, frag in vals:
        add(id, "TOML type" if not id.startswith(("file", "path")) else "paths",
            toml_edit(_set(key, value)), [frag])  # fmt: skip
    units_typos = [("units-degs", "glove.units", "degs"), ("units-DEG", "glove.units", "DEG"),
                   ("units-radians", "glove.units", "radians"),
                   ("position-cms", "tracker.position_units", "cms"),
                   ("position-meters", "tracker.position_units", "meters"),
                   ("position-inch", "tracker.position_units", "inch")]  # fmt: skip
    for id, key, value in units_typos:
        add(id, "unit typo", toml_edit(_set(key, value)), [T, f"'{key}'", repr(value)])
    add("units-rad-for-deg", "unit typo (implausible)", toml_edit(_set("glove.units", "rad")),
        ["glove.csv", "wrong units"])  # fmt: skip
    add("raw-without-gain", "TOML type", toml_edit(_set("glove.units", "raw")),
        [T, "'glove.gain'"])  # fmt: skip
    add("raw-gain-short", "TOML type",
        toml_edit(lambda m: m["glove"].update(units="raw", gain=[1.0] * 17, offset=[0.0] * 18)),
        [T, "'glove.gain'"])  # fmt: skip
    add("raw-gain-strings", "TOML type",
        toml_edit(lambda m: m["glove"].update(units="raw", gain=["a"] * 18, offset=[0.0] * 18)),
        [T, "'glove.gain'"])  # fmt: skip
    add("image-10GB-claimed", "TOML type",
        toml_edit(lambda m: m["range"][0]["intrinsics"].update(width=70_000, height=70_000)),
        [T, "'range[0].intrinsics.width'", "not plausible"])  # fmt: skip
    add("toml-nan-depth-scale", "TOML type", toml_text("depth_scale = 0.001", "depth_scale = nan"),
        [T, "'range[0].depth_scale'"])  # fmt: skip
    add("toml-inf-fx", "TOML type", toml_text("fx = 50.0", "fx = inf"),
        [T, "'range[0].intrinsics.fx'"])  # fmt: skip
    add("toml-nan-in-T", "TOML type",
        toml_text("T_world_source = [[1,0,0,0.1]", "T_world_source = [[1,nan,0,0.1]"),
        [T, "'tracker.T_world_source'"])  # fmt: skip
    add("toml-nan-hand-length", "TOML type", toml_text("hand_length = 0.18", "hand_length = nan"),
        [T, "'subject.hand_length'"])  # fmt: skip
    add("toml-date", "TOML type", toml_text('hand = "right"', "hand = 1979-05-27"),
        [T, "'hand'"])  # fmt: skip
    # --- unknown format, missing tables
    for id, value in (
        ("format-v2", "grasptrace-recording/2"),
        ("format-empty", ""),
        ("format-upper", "GRASPTRACE-RECORDING/1"),
        ("format-other", "rosbag"),
    ):
        add(id, "unknown format", toml_edit(_set("format", value)), [T, "'format'", repr(value)])
    add("format-missing", "unknown format", toml_edit(_del("format")), [T, "'format'"])
    add("hand-missing", "TOML type", toml_edit(_del("hand")), [T, "'hand'"])
    add("no-tracker", "missing table", toml_edit(_del("tracker")), [T, "'tracker'"])
    add(
        "no-hand-source",
        "missing table",
        toml_edit(lambda m: (m.pop("glove"), m.pop("tracker"))),
        [T, "'glove'"],
    )
    add("range-no-file-key", "missing key", toml_edit(_del("range.0.file")), [T, "'range[0].file'"])
    add("range-no-intrinsics", "missing key", toml_edit(_del("range.0.intrinsics")),
        [T, "'range[0].intrinsics'"])  # fmt: skip
    add("intrinsics-no-fx", "missing key", toml_edit(_del("range.0.intrinsics.fx")),
        [T, "'range[0].intrinsics.fx'"])  # fmt: skip
    add("object-no-name", "missing key", toml_edit(_del("objects.0.name")),
        [T, "'objects[0].name'"])  # fmt: skip
    add(
        "object-duplicate",
        "TOML type",
        toml_edit(lambda m: m["objects"].append(dict(m["objects"][0]))),
        [T, "'objects[1].name'"],
    )
    add(
        "range-duplicate-role",
        "TOML type",
        toml_edit(lambda m: m["range"].append(dict(m["range"][0]))),
        [T, "'range[1].role'"],
    )
    add(
        "object-wrong-suffix",
        "meshes",
        _chain(
            lambda r: shutil.copy(r / "objects/box.ply", r / "objects/box.dae"),
            toml_edit(_set("objects.0.file", "objects/box.dae")),
        ),
        ["objects/box.dae", ".dae"],
    )
    add(
        "unknown-keys",
        "TOML extra keys (valid)",
        toml_text(None, '\n[camera]\nfps = 30\n[extra]\nx = "y"\n'),
        ok=True,
    )
    add("missing-bundle-toml", "missing file", lambda r: (r / T).unlink(), [T, "missing"])
    add("toml-is-directory", "missing file", lambda r: ((r / T).unlink(), (r / T).mkdir()),
        [T, "missing"])  # fmt: skip
    # --- paths escaping the bundle
    add("symlink-outside", "paths", outside_file("glove.csv"), ["'glove.file'"])
    add("symlink-etc", "paths", symlink("tracker.csv", "/etc/hostname"),
        ["'tracker.file'", "outside the bundle"])  # fmt: skip
    add("symlink-dev-zero", "paths", symlink("glove.csv", "/dev/zero"),
        ["'glove.file'", "outside the bundle"])  # fmt: skip
    add("symlink-loop", "paths",
        _chain(symlink("glove.csv", "loop2.csv"), symlink("loop2.csv", "glove.csv", remove=False)),
        ["'glove.file'"])  # fmt: skip
    add("symlink-dangling", "paths", symlink("glove.csv", "nowhere.csv"), ["glove.csv"])
    add(
        "symlink-dir-outside",
        "paths",
        lambda r: (shutil.rmtree(r / "objects"), os.symlink(r.parent, r / "objects")),
        ["'objects[0].file'", "outside the bundle"],
    )
    add(
        "symlink-inside (valid)",
        "paths (valid)",
        _chain(
            lambda r: shutil.move(r / "glove.csv", r / "range" / "g.csv"),
            symlink("glove.csv", "range/g.csv", remove=False),
        ),
        ok=True,
    )
    add("fifo", "paths", _fifo("glove.csv"), ["glove.csv"])
    # --- missing files
    for rel, frag in (
        ("glove.csv", "glove.csv"),
        ("tracker.csv", "tracker.csv"),
        ("range/before.png", "range/before.png"),
        ("objects/box.ply", "objects/box.ply"),
    ):
        add(f"missing-{rel}", "missing file", lambda r, rel=rel: (r / rel).unlink(),
            [frag, "does not exist"])  # fmt: skip
    # --- depth PNGs
    P = "range/before.png"
    depth = np.full((48, 64), 1000, dtype=np.uint16)
    pngs = [
        ("png-8bit", png_of(np.full((48, 64), 100, dtype=np.uint8)), "16-bit"),
        ("png-rgb", png_of(np.full((48, 64, 3), 100, dtype=np.uint8)), "16-bit"),
        ("png-rgba", png_of(np.full((48, 64, 4), 100, dtype=np.uint8)), "16-bit"),
        ("png-1bit", png_of(np.ones((48, 64), dtype=bool)), "16-bit"),
        ("png-palette", png_of(np.full((48, 64, 3), 100, dtype=np.uint8), "P"), "16-bit"),
        ("png-gray-alpha", png_of(np.full((48, 64, 3), 100, dtype=np.uint8), "LA"), "16-bit"),
        ("png-wrong-size", png_of(np.full((24, 32), 1000, dtype=np.uint16)), "32x24"),
        ("png-transposed", png_of(np.full((64, 48), 1000, dtype=np.uint16)), "48x64"),
        ("png-all-zero", png_of(np.zeros((48, 64), dtype=np.uint16)), "all zero"),
        ("png-jpeg", jpeg_bytes, "JPEG"),
        ("png-empty", b"", P),
        ("png-garbage", lambda: _rng("png").integers(0, 256, 3000, dtype=np.uint8).tobytes(), P),
        ("png-claims-10GB", claimed_png(70_000, 70_000), P),
        ("png-claims-64x48-no-data", claimed_png(64, 48), P),
        ("png-csv-inside", b"t,x\n0,1\n", P),
    ]
    for id, data, frag in pngs:
        add(id, "depth PNG", write_file(P, data), [P, frag])
    add("png-truncated", "depth PNG", truncate(P, 0.5), [P])
    add("png-truncated-sim", "depth PNG", truncate(P, 0.6), [P], base="sim")
    add("png-one-pixel (valid)", "depth PNG (valid)",
        write_file(P, png_of(np.pad(np.full((1, 1), 900, np.uint16), ((20, 27), (30, 33))))),
        ok=True, warn="pixels have a depth")  # fmt: skip
    add(
        "png-all-zero-sim",
        "depth PNG",
        write_file("range/after.png", png_of(np.zeros((480, 640), dtype=np.uint16))),
        ["range/after.png", "all zero"],
        base="sim",
    )
    add(
        "png-8bit-sim",
        "depth PNG",
        write_file("range/before.png", png_of(np.full((480, 640), 7, dtype=np.uint8))),
        ["range/before.png", "16-bit"],
        base="sim",
    )
    del depth
    # --- PLY point clouds (writer base: range/before.ply)
    R = "range/before.ply"
    plys = [
        ("ply-no-vertices", ply_text(VERTS.format(n=0)), "no vertices"),
        ("ply-claims-1e9", ply_text(VERTS.format(n=10**9), "0 0 0\n"), "claims"),
        ("ply-negative-count", ply_text(VERTS.format(n=-5)), "claims"),
        ("ply-count-word", ply_text("element vertex many\nproperty float x\n"), "not an integer"),
        ("ply-no-magic", b"format ascii 1.0\nend_header\n", "magic"),
        ("ply-no-end-header", b"ply\nformat ascii 1.0\n" + b"comment x\n" * 600, "end_header"),
        ("ply-nan", ply_text(VERTS.format(n=3), "0 0 0\nnan 0 0\n1 1 1\n"), "non-finite"),
        ("ply-word", ply_text(VERTS.format(n=2), "0 0 zero\n1 1 1\n"), R),
        ("ply-short-body", ply_text(VERTS.format(n=5), "0 0 0\n"), R),
        ("ply-empty", b"", R),
        (
            "ply-binary-truncated",
            lambda: (
                ply_text(VERTS.format(n=1000)).replace(b"ascii", b"binary_little_endian")
                + b"\x00" * 100
            ),
            R,
        ),
        ("ply-faces-only", ply_text(FACES.format(n=1), "3 0 1 2\n"), R),
    ]
    for id, data, frag in plys:
        add(id, "PLY point cloud", write_file(R, data), [R, frag], base="writer")
    add("ply-truncated", "PLY point cloud", truncate(R, 0.5), [R], base="writer")
    # --- meshes
    OBJ = "objects/box.ply"
    meshes = [
        ("mesh-no-faces", ply_text(VERTS.format(n=3), "0 0 0\n1 0 0\n0 1 0\n"), "no faces"),
        ("mesh-no-vertices", ply_text(VERTS.format(n=0) + FACES.format(n=0)), OBJ),
        ("mesh-degenerate", degenerate_mesh, OBJ),
        ("mesh-nan", nan_mesh, OBJ),
        ("mesh-empty", b"", "empty"),
        (
            "mesh-garbage",
            lambda: b"ply\n" + _rng("mesh").integers(0, 256, 3000, dtype=np.uint8).tobytes(),
            OBJ,
        ),
        (
            "mesh-claims-1e9",
            ply_text(VERTS.format(n=10**9) + FACES.format(n=1), "0 0 0\n"),
            "claims",
        ),
        (
            "mesh-face-index-out-of-range",
            ply_text(VERTS.format(n=3) + FACES.format(n=1), "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"),
            OBJ,
        ),
        ("mesh-1000m", lambda: mesh_ply(trimesh.creation.box((1000.0, 1000.0, 1000.0))), OBJ),
        ("mesh-stl-text", b"solid x\nendsolid x\n", OBJ),
    ]
    for id, data, frag in meshes:
        add(id, "meshes", write_file(OBJ, data), [OBJ, frag])
    add("mesh-not-watertight (valid)", "meshes (valid)", write_file(OBJ, open_box), ok=True,
        warn="not watertight")  # fmt: skip
    add("mesh-single-triangle (valid)", "meshes (valid)",
        write_file(OBJ, ply_text(VERTS.format(n=3) + FACES.format(n=1),
                               "0 0 0\n0.05 0 0\n0 0.04 0\n3 0 1 2\n")),
        ok=True, warn="not watertight")  # fmt: skip
    add(
        "mesh-obj-garbage",
        "meshes",
        _chain(
            write_file("objects/box.obj", b"v 0 0 0\nv x y z\nf 1 2 3\n"),
            toml_edit(_set("objects.0.file", "objects/box.obj")),
        ),
        ["objects/box.obj"],
    )
    add("mesh-obj-no-faces", "meshes",
        _chain(write_file("objects/box.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
               toml_edit(_set("objects.0.file", "objects/box.obj"))),
        ["objects/box.obj", "no faces"])  # fmt: skip
    add(
        "mesh-stl-binary-short",
        "meshes",
        _chain(
            write_file("objects/box.stl", b"\x00" * 80 + struct.pack("<I", 10**8)),
            toml_edit(_set("objects.0.file", "objects/box.stl")),
        ),
        ["objects/box.stl"],
    )
    add("mesh-units-typo-mm", "unit typo", toml_edit(_set("objects.0.units", "mm")),
        [OBJ, "wrong units"])  # fmt: skip
    add("mesh-sim-no-faces", "meshes",
        write_file("objects/cylinder.ply", ply_text(VERTS.format(n=3), "0 0 0\n1 0 0\n0 1 0\n")),
        ["objects/cylinder.ply", "no faces"], base="sim")  # fmt: skip
    # --- object tracks and truth
    add("truth-garbage (valid)", "truth.json (valid)", write_file("truth.json", b"{not json"),
        ok=True, warn="truth.json")  # fmt: skip
    add("truth-nan (valid)", "truth.json (valid)", write_file("truth.json", b'{"noise": NaN}'),
        ok=True, warn="truth.json")  # fmt: skip
    add("track-zero-quaternion", "object track",
        lambda r: _set_field(r / "objects/box_track.csv", 4, "0", 1) + ["norm"],
        ["objects/box_track.csv"], base="writer")  # fmt: skip
    add("tracker-zero-quaternion", "tracker", lambda r: _set_field(
        r / "tracker.csv", 4, "0") + ["norm"], ["tracker.csv"], base="writer")  # fmt: skip
    add("tracker-azimuth-1e5", "giant value", lambda r: _set_field(r / "tracker.csv", 4, "1e5"),
        ["tracker.csv", "'azimuth'"])  # fmt: skip
    add("glove-angle-1e5", "giant value", lambda r: _set_field(r / "glove.csv", 3, "1e5"),
        ["glove.csv", "400"])  # fmt: skip
    add("tracker-position-1e8cm", "giant value", lambda r: _set_field(r / "tracker.csv", 1, "1e8"),
        ["tracker.csv", "'x'", "wrong units"])  # fmt: skip
    add("keypoints-frame", "unit typo", toml_edit(_set("keypoints.frame", "hand")),
        [T, "'keypoints.frame'"], base="kp")  # fmt: skip
    add("keypoints-units", "unit typo", toml_edit(_set("keypoints.units", "metres")),
        [T, "'keypoints.units'"], base="kp")  # fmt: skip
    add("keypoints-in-mm-as-m", "unit typo (valid)", toml_edit(_set("keypoints.units", "mm")),
        ok=True, base="kp")  # fmt: skip
    add("writer-range-kind", "TOML type", toml_edit(_set("range.0.kind", "depth-png")),
        [T, "'range[0].intrinsics'"], base="writer")  # fmt: skip
    add(
        "writer-ply-as-png",
        "depth PNG",
        toml_edit(
            lambda m: m["range"][0].update(
                kind="depth-png",
                depth_scale=0.001,
                intrinsics={"fx": 1.0, "fy": 1.0, "cx": 0.0, "cy": 0.0, "width": 4, "height": 4},
            )
        ),
        ["range/before.ply"],
        base="writer",
    )
    add("sim-format", "unknown format", toml_edit(_set("format", "grasptrace-recording/0")),
        [T, "'format'"], base="sim")  # fmt: skip
    add("sim-units-typo", "unit typo", toml_edit(_set("tracker.position_units", "CM")),
        [T, "'tracker.position_units'"], base="sim")  # fmt: skip
    add("sim-path-escape", "paths", toml_edit(_set("range.1.file", "../range/after.png")),
        [T, "'range[1].file'"], base="sim")  # fmt: skip
    return C


def all_cases() -> list[Case]:
    cases: list[Case] = []
    for base, files in CSV_FILES.items():
        for rel in files:
            for name, (kind, mutate, ok) in csv_mutations(rel).items():
                if base == "sim" and ok:
                    continue
                if rel.endswith("_track.csv") and name in _TRACK_SKIP:
                    continue
                if base == "kp" and name == "clock-shifted":
                    ok = True  # a single stream may start at any time
                expect = () if ok else (rel,)
                cases.append(Case(f"{base}:{rel}:{name}", kind, base, mutate, expect, ok))
    cases += bundle_cases()
    return cases


CASES = all_cases()


def corpus_kinds() -> Counter:
    return Counter(c.kind for c in CASES)


def test_corpus_is_large_and_ids_unique():
    assert len(CASES) >= 200
    assert len({c.id for c in CASES}) == len(CASES)
    kinds = corpus_kinds()
    for kind in ("truncated", "binary garbage", "wrong column count", "wrong column name",
                 "wrong column order", "NaN/inf", "non-monotonic time", "duplicated time",
                 "zero-length stream", "one-row stream", "giant value", "unit typo",
                 "TOML syntax", "TOML type", "unknown format", "depth PNG", "PLY point cloud",
                 "meshes", "paths", "missing file", "empty file"):  # fmt: skip
        assert kinds[kind] > 0, kind


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_malformed_bundle(case: Case, base_root, tmp_path):
    root = tmp_path / "rec"
    shutil.copytree(base_root(case.base), root, symlinks=True)
    extra = _fragments(case.mutate(root))
    before = hashes(root)
    rc, out, err = run_cli(["validate", str(root)])
    assert "Traceback" not in err + out
    if case.ok:
        assert rc == 0, err
        assert err == ""
        if case.warn and not case.analyze:
            assert case.warn in out
    else:
        assert rc == 2, (rc, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        msg = lines[0]
        assert msg.startswith(f"grasptrace validate: {root}: "), msg
        for frag in (*case.expect, *extra):
            assert frag in msg, (frag, msg)
        detail = msg[len(f"grasptrace validate: {root}: ") :]
        # The message names a file of the bundle first.
        assert detail.split(",")[0].split(":")[0].strip() != "", msg
    assert hashes(root) == before
    if not case.analyze:
        return
    out_dir = tmp_path / "out"
    rc_a, out_a, err_a = run_cli(["analyze", str(root), "-o", str(out_dir), "-q"])
    assert "Traceback" not in err_a + out_a
    assert hashes(root) == before, "analyze wrote inside the recording"
    if case.ok:
        assert rc_a == 0, err_a
        doc = json.loads((out_dir / "task.json").read_text())
        assert task_errors(doc) == []
        if case.warn:
            assert any(case.warn in w for w in doc["warnings"]), doc["warnings"]
    else:
        assert rc_a == 2, (rc_a, err_a)
        assert err_a.strip() == "grasptrace analyze: " + detail, (err_a, detail)
        assert not out_dir.exists()
    leftovers = [p.name for p in tmp_path.iterdir() if p.name not in ("rec", "out")]
    assert [x for x in leftovers if not x.startswith("outside-")] == []


@pytest.mark.skipif(os.geteuid() == 0, reason="running as root: file permissions do not apply")
def test_unreadable_file(base_root, tmp_path):
    root = tmp_path / "rec"
    shutil.copytree(base_root("factory"), root)
    (root / "glove.csv").chmod(0)
    rc, _, err = run_cli(["validate", str(root)])
    assert rc == 2 and "glove.csv" in err and "permission" in err.lower()


def test_missing_bundle_folder(tmp_path):
    rc, _, err = run_cli(["validate", str(tmp_path / "nowhere")])
    assert rc == 2 and "does not exist" in err
    (tmp_path / "file").write_text("x")
    rc, _, err = run_cli(["validate", str(tmp_path / "file")])
    assert rc == 2 and "recording" in err and "Traceback" not in err


# ------------------------------------------------------------------------------- properties

_VALID_CSV = (
    "t,x,y,z,azimuth,elevation,roll\n"
    + "\n".join(f"{0.1 * i:.1f},{i},2,3,{10 * i},0,-5" for i in range(8))
    + "\n"
).encode()
_ALPHABET = b'0123456789.,-+eE \n\r\tnaif\x00\xff"'
_COLS = ("t", "x", "y", "z", "azimuth", "elevation", "roll")


@st.composite
def mangled(draw) -> bytes:
    data = bytearray(_VALID_CSV)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "truncate"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "truncate":
            del data[i:]
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 6))]
        else:
            chunk = bytes(draw(st.lists(st.sampled_from(_ALPHABET), min_size=1, max_size=6)))
            if op == "insert":
                data[i:i] = chunk
            else:
                data[i : i + len(chunk)] = chunk
    return bytes(data)


@settings(max_examples=300, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(data=mangled())
def test_property_csv_reader_never_crashes(data, tmp_path):
    p = tmp_path / "tracker.csv"
    p.write_bytes(data)
    try:
        table = read_numeric_csv(p, _COLS, label="tracker.csv")
    except RecordingError as exc:
        assert exc.file == "tracker.csv"
        assert str(exc).startswith("tracker.csv")
        if exc.row is not None:
            assert 1 <= exc.row <= data.count(b"\n") + 1
        return
    assert table.ndim == 2 and table.shape[1] == len(_COLS) and table.shape[0] >= 1
    assert np.isfinite(table[:, 0]).all() and (np.diff(table[:, 0]) > 0).all()
    assert not np.isinf(table).any()


_TOML_ALPHABET = '"[]{}=,.\n #0123456789abcdefnrtu\\'


@st.composite
def mangled_toml(draw) -> str:
    from bundle_factory import TOML

    text = TOML
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(text) - 1))
        j = i + draw(st.integers(0, 8))
        chunk = "".join(draw(st.lists(st.sampled_from(_TOML_ALPHABET), max_size=4)))
        text = text[:i] + chunk + text[j:]
    return text


@settings(max_examples=120, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(text=mangled_toml())
def test_property_toml_edits_never_crash(text, base_root, tmp_path_factory):
    root = tmp_path_factory.mktemp("t") / "rec"
    shutil.copytree(base_root("factory"), root)
    (root / "recording.toml").write_text(text)
    try:
        rec = load_recording(root)
    except RecordingError as exc:
        assert exc.file, str(exc)
        assert exc.key or exc.row or "TOML" in str(exc) or exc.file != "recording.toml", str(exc)
        return
    assert rec.n >= 2 and np.isfinite(rec.t).all()
