"""BVH hand skeletons to recording bundles, and keypoints to BVH.

A BVH file is a joint hierarchy (``ROOT``/``JOINT`` with an ``OFFSET`` from the parent and
``CHANNELS``, ``End Site`` leaves) followed by ``MOTION``: ``Frames:``, ``Frame Time:`` and one
line of channel values per frame. Forward kinematics: each joint's pose in its parent is
``translate(OFFSET + position channels) @ R1 @ R2 @ R3``, the rotation channels (degrees) in
the order listed; a joint centre is the joint's origin, an end site the point ``OFFSET`` in its
joint's frame.

Joint names map to the 21 keypoints of hand-model.md by a default for the common naming
(``WRIST``, ``THUMB_CMC``, ``THUMB_MCP``, ``THUMB_IP``, ``THUMB_TIP``, ``INDEX_MCP``,
``INDEX_PIP``, ``INDEX_DIP``, ``INDEX_TIP``, ..., ``LITTLE_...`` or ``PINKY_...``; matched
without regard to case), or an explicit map. A fingertip is the joint mapped to ``<digit>_tip``,
else the end site of the digit's last joint (DIP; thumb IP); where that end site has zero
length the tip is added by the hand-model proportions: the distal phalanx is
``L_dist / L_mid`` (thumb ``L_dist / L_prox``, hand-model.md) times the file's previous bone,
pointing along that bone as turned by the last joint's rotation.

Units (``dm``, ``cm``, ``mm``, ``m``) and the up axis (``y``, the BVH habit, or ``z``) are turned
into the world of recording.md (metres, z up; y up becomes z up by a +90 degree turn about x).
"""

from __future__ import annotations

import os
import pathlib
import warnings as _warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.errors import GrasptraceError, ImportFormatError
from grasptrace.hand import KEYPOINT_INDEX, KEYPOINT_NAMES, hand_frames_from_keypoints
from grasptrace.importers._common import (
    ImportResult,
    check_source,
    from_world,
    rotation_to_world,
    source_table,
    to_world,
    unit_scale,
    write_bundle,
)
from grasptrace.io import read_mesh
from grasptrace.transforms import make_transform, rot_x, rot_y, rot_z

__all__ = [
    "BvhJoint",
    "BvhData",
    "read_bvh",
    "bvh_forward_kinematics",
    "default_joint_map",
    "bvh_keypoints",
    "import_bvh",
    "export_bvh",
]

_ROT = {"Xrotation": rot_x, "Yrotation": rot_y, "Zrotation": rot_z}
_POS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
# Distal phalanx length over the previous bone's (hand-model.md segment table).
_TIP_RATIO = {
    "thumb": 0.158 / 0.196,
    "index": 0.097 / 0.143,
    "middle": 0.108 / 0.170,
    "ring": 0.107 / 0.165,
    "little": 0.093 / 0.117,
}
_LAST_JOINT = {
    "thumb": "thumb_ip",
    "index": "index_dip",
    "middle": "middle_dip",
    "ring": "ring_dip",
    "little": "little_dip",
}
_CHAINS = {
    "thumb": ("thumb_cmc", "thumb_mcp", "thumb_ip"),
    "index": ("index_mcp", "index_pip", "index_dip"),
    "middle": ("middle_mcp", "middle_pip", "middle_dip"),
    "ring": ("ring_mcp", "ring_pip", "ring_dip"),
    "little": ("little_mcp", "little_pip", "little_dip"),
}
_ROT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
_ALL_CHANNELS = ("Xposition", "Yposition", "Zposition") + _ROT_CHANNELS


@dataclass(frozen=True)
class BvhJoint:
    """One joint of a BVH hierarchy.

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent joint, -1 for the root.
    offset : (3,) float
        Offset from the parent, file units.
    channels : tuple of str
    column : int
        Index of the joint's first channel in a frame's values.
    end_site : (3,) float or None
        The end site's offset, file units, if the joint has one.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    column: int
    end_site: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class BvhData:
    """A parsed BVH file.

    Attributes
    ----------
    file : str
    joints : tuple of BvhJoint
        Parents before children.
    frame_time : float
        s.
    motion : (n, channels) float
        Channel values per frame (file units, degrees).
    """

    file: str
    joints: tuple[BvhJoint, ...]
    frame_time: float
    motion: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """(n,) float: frame times from 0, s."""
        return np.arange(self.motion.shape[0]) * self.frame_time

    def index(self, name: str) -> int:
        return [j.name for j in self.joints].index(name)


class _Tokens:
    def __init__(self, lines: list[str], label: str) -> None:
        self.items = [(tok, k + 1) for k, ln in enumerate(lines) for tok in ln.split()]
        self.pos = 0
        self.label = label
        self.last_line = len(lines)

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise ImportFormatError(
                f"the file ends where {what} was expected: it is truncated",
                file=self.label,
                row=self.last_line,
            )
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok != word:
            raise ImportFormatError(f"expected {word!r}, found {tok!r}", file=self.label, row=line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise ImportFormatError(
                f"expected a number ({what}), found {tok!r}", file=self.label, row=line
            ) from None
        if not np.isfinite(v):
            raise ImportFormatError(
                f"{what} must be finite, found {tok}", file=self.label, row=line
            )
        return v

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None


def read_bvh(path: str | os.PathLike) -> BvhData:
    """Parse a BVH file.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    BvhData

    Raises
    ------
    ImportFormatError
        For a syntax error (naming the line), unknown channels, duplicate joint names, or a
        MOTION block whose frames do not match ``Frames:`` or the channel count.
    """
    p = check_source(path, "BVH file")
    label = str(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ImportFormatError(f"not a text file: {exc}", file=label) from None
    lines = text.splitlines()
    motion_line = next((k for k, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    if motion_line is None:
        raise ImportFormatError("no MOTION section: truncated or not a BVH file", file=label)
    tk = _Tokens(lines[:motion_line], label)
    tk.expect("HIERARCHY")
    tk.expect("ROOT")
    joints: list[dict] = []
    n_columns = 0

    def parse_joint(parent: int) -> None:
        nonlocal n_columns
        name, line = tk.next("a joint name")
        if name in (j["name"] for j in joints):
            raise ImportFormatError(f"joint name {name!r} used twice", file=label, row=line)
        tk.expect("{")
        tk.expect("OFFSET")
        offset = np.array([tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")])
        channels: tuple[str, ...] = ()
        if tk.peek() == "CHANNELS":
            tk.next("CHANNELS")
            count = tk.number("the channel count")
            if count != int(count) or not 0 <= count <= 6:
                raise ImportFormatError(f"expected 0 to 6 channels, found {count}", file=label)
            chans = []
            for _ in range(int(count)):
                ch, cl = tk.next("a channel name")
                if ch not in _ALL_CHANNELS:
                    raise ImportFormatError(
                        f"unknown channel {ch!r} (expected X/Y/Z position or rotation)",
                        file=label,
                        row=cl,
                    )
                chans.append(ch)
            channels = tuple(chans)
        me = len(joints)
        joints.append(dict(name=name, parent=parent, offset=offset, channels=channels,
                           column=n_columns, end_site=None))  # fmt: skip
        n_columns += len(channels)
        while True:
            tok, tl = tk.next("JOINT, End Site or '}'")
            if tok == "}":
                return
            if tok == "JOINT":
                parse_joint(me)
            elif tok == "End":
                tk.expect("Site")
                tk.expect("{")
                tk.expect("OFFSET")
                joints[me]["end_site"] = np.array(
                    [tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")]
                )
                tk.expect("}")
            else:
                raise ImportFormatError(
                    f"expected JOINT, End Site or '}}', found {tok!r}", file=label, row=tl
                )

    parse_joint(-1)
    if tk.peek() is not None:
        tok, tl = tk.next("")
        raise ImportFormatError(f"unexpected {tok!r} after the hierarchy", file=label, row=tl)
    # MOTION header
    rest = lines[motion_line + 1 :]
    k = 0
    while k < len(rest) and not rest[k].strip():
        k += 1
    frames_line = motion_line + 2 + k
    parts = rest[k].split() if k < len(rest) else []
    if len(parts) != 2 or parts[0] != "Frames:" or not parts[1].isdigit():
        raise ImportFormatError(
            f"expected 'Frames: <count>', found {' '.join(parts)!r}", file=label, row=frames_line
        )
    n_frames = int(parts[1])
    parts = rest[k + 1].split() if k + 1 < len(rest) else []
    try:
        ok = len(parts) == 3 and parts[:2] == ["Frame", "Time:"]
        dt = float(parts[2]) if ok else float("nan")
    except ValueError:
        dt = float("nan")
    if not (np.isfinite(dt) and dt > 0):
        raise ImportFormatError(
            f"expected 'Frame Time: <seconds>' (> 0), found {' '.join(parts)!r}",
            file=label,
            row=frames_line + 1,
        )
    data_lines = rest[k + 2 :]
    while data_lines and not data_lines[-1].strip():
        data_lines.pop()
    first = frames_line + 2
    if len(data_lines) != n_frames:
        raise ImportFormatError(
            f"'Frames: {n_frames}' but {len(data_lines)} frame lines follow"
            + (": the file is truncated" if len(data_lines) < n_frames else ""),
            file=label,
            row=frames_line,
        )
    if n_frames < 1:
        raise ImportFormatError("no frames", file=label, row=frames_line)
    rows = [ln.split() for ln in data_lines]
    for r, fields in enumerate(rows):
        if len(fields) != n_columns:
            raise ImportFormatError(
                f"expected {n_columns} channel values, found {len(fields)}",
                file=label,
                row=first + r,
            )
    try:
        motion = np.array(rows, dtype=float).reshape(n_frames, n_columns)
    except ValueError:
        for r, fields in enumerate(rows):
            for f in fields:
                try:
                    float(f)
                except ValueError:
                    raise ImportFormatError(
                        f"not a number: {f!r}", file=label, row=first + r
                    ) from None
        raise
    if not np.all(np.isfinite(motion)):
        r = int(np.argmax(~np.all(np.isfinite(motion), axis=1)))
        raise ImportFormatError("non-finite channel value", file=label, row=first + r)
    return BvhData(label, tuple(BvhJoint(**j) for j in joints), dt, motion)


def bvh_forward_kinematics(data: BvhData) -> np.ndarray:
    """Global joint poses of every frame, in the file's axes and units.

    Parameters
    ----------
    data : BvhData

    Returns
    -------
    (n, J, 4, 4) float
        Pose of each joint's frame in the file's frame, per frame.
    """
    n = data.motion.shape[0]
    G = np.empty((n, len(data.joints), 4, 4))
    for j, joint in enumerate(data.joints):  # loop over joints (tens), not frames
        trans = np.broadcast_to(joint.offset, (n, 3)).copy()
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for c, ch in enumerate(joint.channels):
            v = data.motion[:, joint.column + c]
            if ch in _POS:
                trans[:, _POS[ch]] += v
            else:
                R = R @ _ROT[ch](np.deg2rad(v))
        L = make_transform(R, trans)
        G[:, j] = L if joint.parent < 0 else G[:, joint.parent] @ L
    return G


def _norm(name: str) -> str:
    return "".join(ch for ch in name.upper() if ch.isalnum())


def default_joint_map(names: Sequence[str]) -> dict[str, str]:
    """Keypoint -> joint name for the common naming (``WRIST``, ``INDEX_MCP`` ... ``_TIP``).

    Matching ignores case and non-alphanumerics; ``PINKY`` stands for ``LITTLE``.
    """
    by_norm = {_norm(nm): nm for nm in names}
    out = {}
    for k in KEYPOINT_NAMES:
        for cand in (k, k.replace("little", "pinky")):
            if _norm(cand) in by_norm:
                out[k] = by_norm[_norm(cand)]
                break
    return out


def bvh_keypoints(
    data: BvhData,
    *,
    joint_map: Mapping[str, str] | None = None,
    units: str = "cm",
    up: str = "y",
) -> tuple[np.ndarray, list[str]]:
    """The 21 keypoints of a BVH hand in the world of recording.md.

    Parameters
    ----------
    data : BvhData
    joint_map : dict of str to str, optional
        Keypoint -> joint name; default :func:`default_joint_map`.
    units : {"m", "dm", "cm", "mm"}
    up : {"y", "z"}

    Returns
    -------
    keypoints_W : (n, 21, 3) float
        Metres, z up; NaN for keypoints the file does not have.
    notes : list of str
        Tips added by proportion, keypoints missing.

    Raises
    ------
    ImportFormatError
        If the map names joints the file lacks, or the wrist is not mapped.
    """
    names = [j.name for j in data.joints]
    jm = dict(joint_map) if joint_map is not None else default_joint_map(names)
    for k, v in jm.items():
        if k not in KEYPOINT_INDEX:
            raise ImportFormatError(f"{k!r} is not a keypoint name of hand-model.md", key=k)
        if v not in names:
            raise ImportFormatError(
                f"the joint map names joint {v!r} for {k}, but the file's joints are "
                f"{', '.join(names)}",
                file=data.file,
                key=k,
            )
    if "wrist" not in jm:
        raise ImportFormatError(
            "no joint maps to the wrist (expected a joint named WRIST, or give a joint map); "
            f"the file's joints are {', '.join(names)}",
            file=data.file,
        )
    scale = unit_scale(units)
    G = bvh_forward_kinematics(data)
    n = data.motion.shape[0]
    kp = np.full((n, 21, 3), np.nan)
    for k, v in jm.items():
        kp[:, KEYPOINT_INDEX[k]] = G[:, data.index(v), :3, 3]
    notes = []
    for digit, last in _LAST_JOINT.items():
        tip = f"{digit}_tip"
        if tip in jm or last not in jm:
            continue
        j = data.index(jm[last])
        joint = data.joints[j]
        if joint.end_site is None:
            continue
        if np.linalg.norm(joint.end_site) * scale > 1e-9:
            kp[:, KEYPOINT_INDEX[tip]] = (G[:, j, :3, :3] @ joint.end_site) + G[:, j, :3, 3]
        else:
            bone = joint.offset
            length = float(np.linalg.norm(bone))
            if length == 0.0:
                notes.append(f"{tip}: the end site and the previous bone have zero length: missing")
                continue
            vec = bone * _TIP_RATIO[digit]
            kp[:, KEYPOINT_INDEX[tip]] = (G[:, j, :3, :3] @ vec) + G[:, j, :3, 3]
            notes.append(
                f"{tip}: added by the hand-model proportions (the end site of {joint.name} "
                "has zero length)"
            )
    absent = [k for k in KEYPOINT_NAMES if np.isnan(kp[0, KEYPOINT_INDEX[k], 0])]
    if absent:
        notes.append(f"not in the file (left missing): {', '.join(absent)}")
    return to_world(kp, units, up), notes


def _object_track(path: pathlib.Path, units: str, up: str) -> tuple[np.ndarray, np.ndarray]:
    data = read_bvh(path)
    G = bvh_forward_kinematics(data)[:, 0]
    C = rotation_to_world(up)
    R = C @ G[:, :3, :3]
    p = to_world(G[:, :3, 3], units, up)
    return data.t, make_transform(R, p)


def import_bvh(
    src: str | os.PathLike,
    out: str | os.PathLike,
    *,
    units: str = "cm",
    up: str = "y",
    joint_map: Mapping[str, str] | None = None,
    hand: str = "right",
    subject: dict | None = None,
    objects: Sequence[tuple[str, str | os.PathLike, str | os.PathLike]] = (),
    overwrite: bool = False,
) -> ImportResult:
    """Import a BVH hand skeleton (and optional object BVHs) as a keypoint bundle.

    Parameters
    ----------
    src : path-like
        The hand's BVH.
    out : path-like
        The bundle folder to create.
    units, up, joint_map
        See :func:`bvh_keypoints`.
    hand : {"right", "left"}
    subject : dict, optional
        ``hand_length``, ``hand_breadth`` (m).
    objects : sequence of (name, bvh path, mesh path)
        Each object's pose is the root joint of its BVH (same units and up axis); the mesh
        (metres, its own frame) goes to ``objects/<name>.ply``.
    overwrite : bool

    Returns
    -------
    ImportResult
    """

    from grasptrace.writer import KeypointStream, ObjectModel

    src = check_source(src, "BVH file")
    data = read_bvh(src)
    kp, notes = bvh_keypoints(data, joint_map=joint_map, units=units, up=up)
    t = data.t
    models = []
    extra = []
    for name, bvh_path, mesh_path in objects:
        bp = check_source(bvh_path, f"object {name!r} BVH")
        mp = check_source(mesh_path, f"object {name!r} mesh")
        ot, T = _object_track(bp, units, up)
        mesh = read_mesh(mp)
        models.append(ObjectModel(name, mesh, "m", (ot, T)))
        extra.append(f"{name}: {bp.name} ({source_table('', '', bp)['sha256']}), mesh {mp.name}")
    description = (
        f"imported from {src.name} (BVH, {len(t)} frames, frame time {data.frame_time:g} s, "
        f"units {units}, {up} up). " + " ".join(n + "." for n in notes)
    )
    source = source_table(
        "grasptrace.importers.bvh",
        "bvh",
        src,
        {"units": units, "up": up, "frame_time_s": data.frame_time}
        | ({"objects": extra} if extra else {}),
    )
    bundle = write_bundle(
        out,
        overwrite=overwrite,
        hand=hand,
        description=description,
        subject=subject,
        keypoints=KeypointStream(t, kp, "m"),
        objects=models,
        source=source,
    )
    return ImportResult(bundle, len(t), float(t[-1] - t[0]), tuple(notes))


# ------------------------------------------------------------------------------ export


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 3, 3) least rotations taking unit vectors a (n, 3) onto unit vectors b (n, 3)."""
    v = np.cross(a, b)
    c = np.sum(a * b, axis=1)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.eye(3) + K + (K @ K) / (1.0 + c)[:, None, None]
    flip = c < -1.0 + 1e-12
    if flip.any():  # half turn about an axis orthogonal to a
        aa = a[flip]
        k = np.cross(aa, np.where(np.abs(aa[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
        k /= np.linalg.norm(k, axis=1)[:, None]
        R[flip] = 2.0 * k[:, :, None] * k[:, None, :] - np.eye(3)
    return R


def _euler_zxy(R: np.ndarray) -> np.ndarray:
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the matrix still matches
        return Rotation.from_matrix(R).as_euler("ZXY", degrees=True)


def _fmt(values: np.ndarray) -> list[str]:
    return [" ".join(repr(float(x)) for x in row) for row in values]


def export_bvh(
    keypoints_W: np.ndarray,
    t: np.ndarray,
    path: str | os.PathLike,
    *,
    units: str = "cm",
    up: str = "y",
    side: str = "right",
) -> float:
    """Write keypoints as a BVH hand skeleton that :func:`import_bvh` reads back.

    The hierarchy: ``WRIST`` (root, 6 channels: the hand frame of hand-model.md "Keypoint
    input"); under it each digit's base joint (``THUMB_CMC``, ``INDEX_MCP``, ...) with 6
    channels (its position in the wrist frame, so that a palm arch is kept), then the digit's
    joints with 3 rotation channels (``Zrotation Xrotation Yrotation``) and an end site at the
    fingertip. Joints with position channels have a zero ``OFFSET`` (readers that add or that
    replace agree). Bone offsets are the median bone lengths along the first frame's bone
    directions; rotations are the least turns that align each bone (so the twist about a bone
    is not represented: keypoints carry none).

    Parameters
    ----------
    keypoints_W : (n, 21, 3) float
        Metres, world frame (z up); every keypoint present in every frame.
    t : (n,) float
        Uniformly spaced times, s (BVH stores a frame time; the start time is not kept).
    path : path-like
    units : {"m", "dm", "cm", "mm"}
    up : {"y", "z"}
    side : {"right", "left"}

    Returns
    -------
    float
        The largest change of a bone's length over the frames, m: a BVH has fixed bone
        lengths, so keypoints are reproduced to about this distance (0 for a rigid skeleton).

    Raises
    ------
    GrasptraceError
        Missing keypoints, non-uniform times, or a degenerate hand frame.
    """
    kp = np.asarray(keypoints_W, dtype=float)
    t = np.asarray(t, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise GrasptraceError(f"keypoints must have shape (n, 21, 3), found {kp.shape}")
    n = kp.shape[0]
    if not np.all(np.isfinite(kp)):
        f = int(np.argmax(~np.all(np.isfinite(kp), axis=(1, 2))))
        raise GrasptraceError(f"export_bvh: frame {f} has missing keypoints; BVH cannot hold gaps")
    if t.shape != (n,) or n < 1:
        raise GrasptraceError(f"t must have shape ({n},), found {t.shape}")
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0 / 30.0
    if n > 1 and (dt <= 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-6 * max(dt, 1e-9) + 1e-9):
        raise GrasptraceError("export_bvh: times must be uniformly spaced (BVH has one frame time)")
    T_W_Hs, ok = hand_frames_from_keypoints(kp, side)
    if not ok.all():
        raise GrasptraceError(f"export_bvh: degenerate hand frame in frame {int(np.argmin(ok))}")
    C = rotation_to_world(up)  # file axes -> world axes
    P = from_world(kp, units, up)  # keypoints in file axes and units
    R_root = C.T @ T_W_Hs[:, :3, :3]  # hand frame in file axes
    lines = ["HIERARCHY", "ROOT WRIST", "{", "\tOFFSET 0.0 0.0 0.0",
             "\tCHANNELS 6 " + " ".join(_ALL_CHANNELS)]  # fmt: skip
    columns = [P[:, 0], _euler_zxy(R_root)]
    max_len_err = 0.0
    for digit, chain in _CHAINS.items():
        idx = [KEYPOINT_INDEX[k] for k in chain] + [KEYPOINT_INDEX[f"{digit}_tip"]]
        base = idx[0]
        rel = np.einsum("nji,nj->ni", R_root, P[:, base] - P[:, 0])  # base in the wrist frame
        G_parent = R_root
        depth = 1
        opened = 0
        prev_rest = np.zeros(3)
        for step, (a, b) in enumerate(zip(idx[:-1], idx[1:], strict=True)):
            ind = "\t" * depth
            name = KEYPOINT_NAMES[a].upper()
            lines.append(f"{ind}JOINT {name}")
            lines.append(f"{ind}{{")
            opened += 1
            bone = P[:, b] - P[:, a]
            length = np.linalg.norm(bone, axis=1)
            med = float(np.median(length))
            max_len_err = max(max_len_err, float(np.max(np.abs(length - med))) * unit_scale(units))
            w = np.einsum("nji,nj->ni", G_parent, bone / length[:, None])  # in the parent frame
            rest = w[0] * med  # child offset: the first frame's direction, median length
            L = _min_rotation(np.broadcast_to(rest / med, (n, 3)), w)
            if step == 0:
                lines.append(f"{ind}\tOFFSET 0.0 0.0 0.0")
                lines.append(f"{ind}\tCHANNELS 6 " + " ".join(_ALL_CHANNELS))
                columns += [rel, _euler_zxy(L)]
            else:
                lines.append(f"{ind}\tOFFSET " + " ".join(repr(float(x)) for x in prev_rest))
                lines.append(f"{ind}\tCHANNELS 3 " + " ".join(_ROT_CHANNELS))
                columns.append(_euler_zxy(L))
            G_parent = G_parent @ L
            prev_rest = rest
            depth += 1
        ind = "\t" * depth
        end = " ".join(repr(float(x)) for x in prev_rest)
        lines += [f"{ind}End Site", f"{ind}{{", f"{ind}\tOFFSET {end}", f"{ind}}}"]
        for _ in range(opened):
            depth -= 1
            lines.append("\t" * depth + "}")
    lines.append("}")
    values = np.hstack(columns)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {dt!r}", *_fmt(values)]
    pathlib.Path(path).write_text("\n".join(lines) + "\n", encoding="ascii")
    return max_len_err
