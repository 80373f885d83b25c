"""Importers of foreign recordings: Qualisys TSV marker exports, BVH hand skeletons and keypoint
arrays become recording bundles (recording.md) that ``validate`` and ``analyze`` read as usual.

Each bundle keeps its provenance in ``recording.toml``'s ``[source]`` table (importer, format,
the source file's name, size and SHA-256, and the choices made). ``grasptrace import FORMAT SRC
-o BUNDLE`` is the command line (:func:`add_cli`).
"""

from __future__ import annotations

import argparse

from grasptrace.errors import ImportFormatError
from grasptrace.importers._common import ImportResult
from grasptrace.importers.arrays import (
    export_keypoint_array,
    import_keypoint_array,
    read_keypoint_array,
)
from grasptrace.importers.bvh import export_bvh, import_bvh, read_bvh
from grasptrace.importers.qualisys import import_qualisys, load_marker_map, read_qualisys_tsv

__all__ = [
    "ImportResult",
    "import_qualisys",
    "import_bvh",
    "import_keypoint_array",
    "export_bvh",
    "export_keypoint_array",
    "read_qualisys_tsv",
    "read_bvh",
    "read_keypoint_array",
    "load_marker_map",
    "FORMATS",
    "add_cli",
]

FORMATS = {
    "qualisys": "Qualisys TSV marker export (.tsv) with a marker map",
    "bvh": "BVH hand skeleton (.bvh), optional object BVHs",
    "keypoints": "keypoint array (.npy or .csv), MediaPipe 21 or OpenXR 26 joints",
}


def _pairs(values: list[str] | None, option: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for v in values or []:
        name, sep, path = v.partition("=")
        if not sep or not name or not path:
            raise ImportFormatError(f"{option} expects NAME=PATH, found {v!r}", key=option)
        out[name] = path
    return out


def _subject(args: argparse.Namespace) -> dict | None:
    subject = {}
    if getattr(args, "hand_length", None) is not None:
        subject["hand_length"] = args.hand_length
    if getattr(args, "hand_breadth", None) is not None:
        subject["hand_breadth"] = args.hand_breadth
    return subject or None


def _joint_map(path: str | None) -> dict[str, str] | None:
    if path is None:
        return None
    import pathlib
    import tomllib

    p = pathlib.Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ImportFormatError(f"cannot read the joint map: {exc}", file=str(p)) from None
    table = doc.get("joints", doc)
    if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
        raise ImportFormatError("expected a [joints] table keypoint = joint name", file=str(p))
    return dict(table)


def _run(args: argparse.Namespace) -> int:
    fmt = args.format
    if fmt == "qualisys":
        res = import_qualisys(
            args.source,
            args.output,
            marker_map=args.map,
            meshes=_pairs(args.mesh, "--mesh"),
            overwrite=args.force,
        )
    elif fmt == "bvh":
        meshes = _pairs(args.object_mesh, "--object-mesh")
        objects = []
        for name, path in _pairs(args.object, "--object").items():
            if name not in meshes:
                raise ImportFormatError(
                    f"object {name!r} needs a mesh: --object-mesh {name}=PATH", key="--object"
                )
            objects.append((name, path, meshes[name]))
        res = import_bvh(
            args.source,
            args.output,
            units=args.units,
            up=args.up,
            joint_map=_joint_map(args.joint_map),
            hand=args.hand,
            subject=_subject(args),
            objects=objects,
            overwrite=args.force,
        )
    else:
        res = import_keypoint_array(
            args.source,
            args.output,
            fps=args.fps,
            layout=args.layout,
            units=args.units,
            up=args.up,
            wrist_local=args.wrist_local,
            hand=args.hand,
            subject=_subject(args),
            overwrite=args.force,
        )
    if not args.quiet:
        for w in res.warnings:
            print(f"  note: {w}")
    print(f"wrote {res.bundle} ({res.frames} frames, {res.duration:.2f} s)")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import`` subcommand to the ``grasptrace`` command line."""
    p = subparsers.add_parser(
        "import",
        help="turn a foreign recording (Qualisys TSV, BVH, keypoint array) into a bundle",
        description="Import a recording in another format as a recording bundle (recording.md)"
        "; the source file's name and SHA-256 are kept in recording.toml [source].",
    )
    fsub = p.add_subparsers(dest="format", metavar="FORMAT", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("source", metavar="SRC", help="the file to import")
        q.add_argument("-o", "--output", metavar="BUNDLE", required=True,
                       help="bundle folder to create")  # fmt: skip
        q.add_argument("--force", action="store_true", help="replace an existing BUNDLE")
        q.add_argument("-q", "--quiet", action="store_true", help="no notes")
        q.set_defaults(func=_run)

    def hand(q: argparse.ArgumentParser) -> None:
        q.add_argument("--hand", choices=("right", "left"), default="right")
        q.add_argument("--hand-length", type=float, metavar="M", help="subject hand length, m")
        q.add_argument("--hand-breadth", type=float, metavar="M", help="subject hand breadth, m")

    q = fsub.add_parser("qualisys", help=FORMATS["qualisys"], description=FORMATS["qualisys"])
    common(q)
    q.add_argument("--map", metavar="TOML",
                   help="marker map (default: the pillow recording's map)")  # fmt: skip
    q.add_argument("--mesh", action="append", metavar="NAME=PATH",
                   help="mesh of an object of the map (overrides the map's mesh)")  # fmt: skip

    q = fsub.add_parser("bvh", help=FORMATS["bvh"], description=FORMATS["bvh"])
    common(q)
    hand(q)
    q.add_argument("--units", choices=("dm", "cm", "mm", "m"), default="cm",
                   help="length unit of the file (default cm)")  # fmt: skip
    q.add_argument("--up", choices=("y", "z"), default="y", help="up axis of the file (default y)")
    q.add_argument("--joint-map", metavar="TOML", help="[joints] keypoint = joint name")
    q.add_argument("--object", action="append", metavar="NAME=BVH",
                   help="an object's pose as the root of a BVH")  # fmt: skip
    q.add_argument("--object-mesh", action="append", metavar="NAME=MESH",
                   help="the object's mesh (metres)")  # fmt: skip

    q = fsub.add_parser("keypoints", help=FORMATS["keypoints"], description=FORMATS["keypoints"])
    common(q)
    hand(q)
    q.add_argument("--fps", type=float, help="frame rate, Hz (unless the CSV has a t column)")
    q.add_argument("--layout", choices=("mediapipe", "openxr"), default="mediapipe")
    q.add_argument("--units", choices=("dm", "cm", "mm", "m"), default="m")
    q.add_argument("--up", choices=("y", "z"), default="z", help="up axis of the file (default z)")
    q.add_argument("--wrist-local", action="store_true",
                   help="keypoints have no global motion (frame = wrist)")  # fmt: skip
