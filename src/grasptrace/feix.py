"""The nearest type of the Feix GRASP taxonomy for each taxonomy leaf (analysis.md §8).

Feix, Romero, Schmiedmayer, Dollar and Kragic, "The GRASP Taxonomy of Human Grasp Types",
IEEE Transactions on Human-Machine Systems 46(1), 2016: 33 grasp types, numbered 1–33, arranged
by opposition (palm, pad, side), virtual-finger assignment, power / intermediate / precision
and thumb position. The correspondence is a table of data, one entry per leaf of
:data:`grasptrace.taxonomy.LEAVES`; docs/feix.md gives the reasoning for each line.
"""

from __future__ import annotations

from dataclasses import dataclass

from grasptrace.errors import GrasptraceError

__all__ = ["FEIX", "FeixType", "feix_block"]


@dataclass(frozen=True)
class FeixType:
    """A Feix type (or, for ``none`` / ``unknown``, the reason there is none).

    Attributes
    ----------
    number : int or None
        Feix et al.'s number (1–33); None when no type corresponds.
    name : str or None
        Its name in Feix et al.
    opposition : str or None
        ``palm``, ``pad`` or ``side``.
    reason : str
        Why this type is the nearest (one line; docs/feix.md repeats it).
    """

    number: int | None
    name: str | None
    opposition: str | None
    reason: str


#: Leaf id -> nearest Feix type [ours, reasoning in docs/feix.md].
FEIX: dict[str, FeixType] = {
    "volar.cylindrical.type1": FeixType(
        4, "Adducted Thumb", "palm",
        "palm and fingers wrap a cylinder while the thumb stays off it, adducted beside the hand",
    ),
    "volar.cylindrical.type2": FeixType(
        2, "Small Diameter", "palm",
        "the coal-hammer grasp: fingers wrap a handle against the palm and the thumb closes"
        " over them (Cutkosky's small-diameter heavy wrap; Large Diameter 1 and Medium Wrap 3"
        " differ only in the size of the object)",
    ),
    "volar.spherical": FeixType(
        11, "Power Sphere", "palm",
        "palm and all digits spread around a ball: contact normals in every direction",
    ),
    "nonvolar.fingertip.prismatic.2": FeixType(
        9, "Palmar Pinch", "pad",
        "thumb pad against one finger pad, nothing else touches",
    ),
    "nonvolar.fingertip.prismatic.3": FeixType(
        8, "Prismatic 2 Finger", "pad",
        "thumb opposes two finger pads on parallel faces",
    ),
    "nonvolar.fingertip.prismatic.4": FeixType(
        7, "Prismatic 3 Finger", "pad",
        "thumb opposes three finger pads on parallel faces",
    ),
    "nonvolar.fingertip.prismatic.5": FeixType(
        6, "Prismatic 4 Finger", "pad",
        "thumb opposes all four finger pads on parallel faces",
    ),
    "nonvolar.fingertip.circular.tripod": FeixType(
        14, "Tripod", "pad",
        "thumb, index and middle pads around a small round object, normals radial",
    ),
    "nonvolar.fingertip.circular.disc": FeixType(
        12, "Precision Disk", "pad",
        "four or five pads around a disc's rim, normals radial in one plane",
    ),
    "nonvolar.composite.prismatic_pinch": FeixType(
        6, "Prismatic 4 Finger", "pad",
        "the paper's stick: thumb opposes the four fingers on a long object, no palm; the"
        " fingers' middle segments touching too is a closer wrap Feix does not separate",
    ),
    "nonvolar.composite.lateral_pinch": FeixType(
        16, "Lateral", "side",
        "thumb pad against the side of the index's middle or proximal segment: side opposition",
    ),
    "nonvolar.composite.hook": FeixType(
        15, "Fixed Hook", "palm",
        "curled fingers carry the load with no thumb opposition (a bag's or toolbox's handle)",
    ),
    "none": FeixType(None, None, None, "no grasp: the hand does not hold the object"),
    "unknown": FeixType(
        None, None, None, "the contacts fit no rule, so no grasp type can be named"
    ),
}  # fmt: skip


def feix_block(leaf: str) -> dict:
    """The task.json ``feix`` entry of a grasp leaf.

    Returns
    -------
    dict
        ``id`` (Feix number or None), ``name``, ``opposition`` and ``reason``.

    Raises
    ------
    GrasptraceError
        If ``leaf`` is not a taxonomy leaf.
    """
    if leaf not in FEIX:
        raise GrasptraceError(f"no Feix correspondence for grasp {leaf!r}: not a taxonomy leaf")
    f = FEIX[leaf]
    return {"id": f.number, "name": f.name, "opposition": f.opposition, "reason": f.reason}
