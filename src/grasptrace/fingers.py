"""Virtual fingers: groups of touching digits that act alike (analysis.md §4).

Each touching digit (and the palm) pushes on the object along its *force direction*, the unit
mean of −normal over its contacts [lit]. A group's cohesive index is the length of the mean of
its members' unit directions (1 when all push one way); the grasp cohesive index is the
member-weighted geometric mean of the groups' indices. Every partition of the touching digits
into at most ``max_groups`` groups (the palm alone in its own group, counting toward the
limit) is searched, and the smallest number of groups whose best grasp cohesive index reaches
``min_cohesive_index`` is kept [ours].
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from grasptrace.contacts import DIGIT_NAMES, ContactWeb, digit_of
from grasptrace.errors import ConfigError

__all__ = [
    "FingersConfig",
    "VirtualFinger",
    "VirtualFingers",
    "force_directions",
    "set_partitions",
    "virtual_fingers",
]

#: Below this length the mean of −normals of one digit has no direction (normals cancel).
_DEGENERATE_NORM = 1e-9
#: Partitions whose grasp cohesive indices differ by less than this are ties.
_TIE = 1e-12


@dataclass(frozen=True)
class FingersConfig:
    """Parameters of the virtual-finger search.

    Attributes
    ----------
    min_cohesive_index : float
        Least grasp cohesive index accepted for a number of groups [ours], default 0.9.
    max_groups : int
        Most virtual fingers, the palm's group included [lit], default 3.
    """

    min_cohesive_index: float = 0.9
    max_groups: int = 3

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_cohesive_index <= 1.0:
            raise ConfigError(
                f"FingersConfig.min_cohesive_index must be in [0, 1], got {self.min_cohesive_index}"
            )
        if self.max_groups < 1:
            raise ConfigError(f"FingersConfig.max_groups must be >= 1, got {self.max_groups}")


@dataclass(frozen=True)
class VirtualFinger:
    """One virtual finger.

    Attributes
    ----------
    members : tuple of str
        Digit names (``"thumb"``, ``"index"``, ...) or ``("palm",)``.
    cohesive_index : float
        Length of the mean of the members' unit force directions, in [0, 1].
    direction : (3,) ndarray
        That mean (not normalised): the group's mean force direction.
    """

    members: tuple[str, ...]
    cohesive_index: float
    direction: np.ndarray

    def to_json(self) -> dict:
        """``{"members": [...], "cohesive_index": float}`` (analysis.md §7)."""
        return {"members": list(self.members), "cohesive_index": float(self.cohesive_index)}


@dataclass(frozen=True)
class VirtualFingers:
    """The virtual fingers of a grasp.

    Attributes
    ----------
    groups : tuple of VirtualFinger
        The palm's group first (if the palm touches), then the digit groups ordered by their
        first member in thumb-to-little order; members in that order too.
    grasp_cohesive_index : float or None
        Member-weighted geometric mean of the groups' indices; None when nothing touches.
    threshold_reached : bool
        Whether `grasp_cohesive_index` reaches ``FingersConfig.min_cohesive_index``.
    units : tuple of str
        The grouped units (``"palm"`` and the touching digits).
    unit_directions : (k, 3) ndarray
        Unit force direction of each unit (zero where a digit's normals cancel).
    warnings : tuple of str
        Why there are no groups, or why the threshold was not reached.
    """

    groups: tuple[VirtualFinger, ...]
    grasp_cohesive_index: float | None
    threshold_reached: bool
    units: tuple[str, ...] = ()
    unit_directions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    warnings: tuple[str, ...] = ()

    def direction_of(self, unit: str) -> np.ndarray | None:
        """Unit force direction (3,) of a digit or the palm, or None if it does not touch."""
        if unit not in self.units:
            return None
        return self.unit_directions[self.units.index(unit)]

    def to_json(self) -> dict:
        """``{"virtual_fingers": [...], "grasp_cohesive_index": float | None}`` (§7)."""
        gci = self.grasp_cohesive_index
        return {
            "virtual_fingers": [g.to_json() for g in self.groups],
            "grasp_cohesive_index": None if gci is None else float(gci),
        }


def force_directions(web: ContactWeb) -> tuple[tuple[str, ...], np.ndarray, tuple[str, ...]]:
    """Force direction of each touching unit: the unit mean of −normal over its contacts.

    Parameters
    ----------
    web : ContactWeb

    Returns
    -------
    units : tuple of str
        ``"palm"`` first if it touches, then the touching digits thumb to little.
    directions : (k, 3) ndarray
        Unit directions; a zero row where a digit's normals cancel (no direction).
    warnings : tuple of str
        One sentence per digit without a direction.
    """
    order = ("palm", *DIGIT_NAMES)
    sums: dict[str, np.ndarray] = {}
    for c in web.contacts:
        unit = digit_of(c.segment) or "palm"
        sums[unit] = sums.get(unit, np.zeros(3)) - np.asarray(c.normal, dtype=float)
    units = tuple(u for u in order if u in sums)
    directions = np.zeros((len(units), 3))
    warnings = []
    for i, u in enumerate(units):
        norm = float(np.linalg.norm(sums[u]))
        if norm > _DEGENERATE_NORM:
            directions[i] = sums[u] / norm
        else:
            warnings.append(
                f"the contact normals of {u} cancel out (|mean| = {norm:.2g}): it has no force "
                "direction and counts as 0 in its group's cohesive index"
            )
    return units, directions, tuple(warnings)


def set_partitions(n: int, max_blocks: int) -> Iterator[tuple[int, ...]]:
    """Every partition of ``range(n)`` into at most `max_blocks` non-empty blocks.

    Partitions are given as restricted growth strings (element i goes to block label[i],
    label[0] == 0, each new label one more than the largest so far), yielded in lexicographic
    order: a fixed order, which makes tie-breaking deterministic.

    Parameters
    ----------
    n : int
        Number of elements (>= 0).
    max_blocks : int
        Most blocks (>= 1).

    Yields
    ------
    tuple of int
        Block label of each element.
    """
    if n == 0:
        yield ()
        return

    def grow(prefix: tuple[int, ...], top: int) -> Iterator[tuple[int, ...]]:
        if len(prefix) == n:
            yield prefix
            return
        for label in range(min(top + 2, max_blocks)):
            yield from grow((*prefix, label), max(top, label))

    yield from grow((0,), 0)


def _group_index(directions: np.ndarray) -> tuple[float, np.ndarray]:
    mean = directions.mean(axis=0)
    return min(float(np.linalg.norm(mean)), 1.0), mean


def _grasp_index(indices: list[float], sizes: list[int]) -> float:
    # Member-weighted geometric mean; any zero index makes the whole grasp 0 (log(0) avoided).
    idx = np.asarray(indices, dtype=float)
    w = np.asarray(sizes, dtype=float)
    if np.any(idx <= 0):
        return 0.0
    return float(np.exp((w * np.log(idx)).sum() / w.sum()))


def virtual_fingers(web: ContactWeb, config: FingersConfig | None = None) -> VirtualFingers:
    """Group the touching digits (and the palm) into virtual fingers.

    Parameters
    ----------
    web : ContactWeb
    config : FingersConfig, optional

    Returns
    -------
    VirtualFingers
        With no groups and ``grasp_cohesive_index = None`` when nothing touches. When no
        partition within ``max_groups`` reaches ``min_cohesive_index``, the best partition with
        the most groups allowed is kept, ``threshold_reached`` is False and a warning says so.

    Notes
    -----
    Among the partitions with the same number of groups the one with the highest grasp
    cohesive index wins; exact ties (within 1e-12) go to the first in the order of
    :func:`set_partitions` over the digits thumb to little.
    """
    cfg = config or FingersConfig()
    units, directions, warnings = force_directions(web)
    warnings = list(warnings)
    if not units:
        return VirtualFingers(
            groups=(),
            grasp_cohesive_index=None,
            threshold_reached=False,
            warnings=("no segment touches the object: there are no virtual fingers",),
        )
    has_palm = units[0] == "palm"
    digits = units[1:] if has_palm else units
    digit_dirs = directions[1:] if has_palm else directions
    digit_blocks = cfg.max_groups - (1 if has_palm else 0)

    palm_group = None
    if has_palm:
        idx, mean = _group_index(directions[:1])
        palm_group = VirtualFinger(("palm",), idx, mean)

    if not digits:
        groups = (palm_group,)
        gci = _grasp_index([palm_group.cohesive_index], [1])
        return VirtualFingers(
            groups=groups,
            grasp_cohesive_index=gci,
            threshold_reached=gci >= cfg.min_cohesive_index,
            units=units,
            unit_directions=directions,
            warnings=tuple(warnings),
        )
    if digit_blocks < 1:
        raise ConfigError(
            f"FingersConfig.max_groups = {cfg.max_groups} leaves no group for the digits "
            "besides the palm's own group"
        )

    # best[k] = (grasp index, partition) for k digit groups; the first best in order wins ties.
    best: dict[int, tuple[float, tuple[int, ...]]] = {}
    for labels in set_partitions(len(digits), digit_blocks):
        k = max(labels) + 1
        lab = np.asarray(labels)
        indices, sizes = [], []
        if palm_group is not None:
            indices.append(palm_group.cohesive_index)
            sizes.append(1)
        for g in range(k):
            members = digit_dirs[lab == g]
            indices.append(_group_index(members)[0])
            sizes.append(len(members))
        gci = _grasp_index(indices, sizes)
        if k not in best or gci > best[k][0] + _TIE:
            best[k] = (gci, labels)

    chosen = None
    for k in sorted(best):
        if best[k][0] >= cfg.min_cohesive_index:
            chosen = k
            break
    reached = chosen is not None
    if chosen is None:
        chosen = max(best)
        total = chosen + (1 if has_palm else 0)
        warnings.append(
            f"no grouping into at most {cfg.max_groups} virtual fingers reaches a grasp cohesive "
            f"index of {cfg.min_cohesive_index}: kept the best with {total} groups "
            f"(index {best[chosen][0]:.3f})"
        )
    gci, labels = best[chosen]
    lab = np.asarray(labels)
    groups = [palm_group] if palm_group is not None else []
    for g in range(chosen):
        sel = np.flatnonzero(lab == g)
        idx, mean = _group_index(digit_dirs[sel])
        groups.append(VirtualFinger(tuple(digits[i] for i in sel), idx, mean))
    return VirtualFingers(
        groups=tuple(groups),
        grasp_cohesive_index=gci,
        threshold_reached=reached,
        units=units,
        unit_directions=directions,
        warnings=tuple(warnings),
    )
