"""Subtasks the range images demand: an object moved, and no grasp found explains it.

Pass 1 finds a grasp where the fingers close while the hand stops (analysis.md §2). People
also move objects without closing their fingers on them: a box pushed with one finger, a card
slid under the palm, an object picked up by fingers that were already closed. The glove shows
no grasp then, but the before/after difference (analysis.md §3) still shows the object gone
from one place (a "taken" region) and standing at another (a "put" region). Nothing but the
demonstrator's hand moves objects on the table, so the hand moved it: the subtask runs from
where the hand stopped with a fingertip at the object to where it stopped again, the
fingertip having travelled the way the object did.

This module only proposes those (grasp, release) frames, with the reason in a warning; the
segmentation builds the subtasks (:func:`grasptrace.segmentation.add_subtasks`) and the passes
treat them like any other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasptrace.elevation import Region, TablePlane
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.profiles import Profiles
from grasptrace.segmentation import Segmentation, true_runs

__all__ = ["MovesConfig", "scene_moves"]


@dataclass(frozen=True)
class MovesConfig:
    """Parameters of the subtasks the scene demands. All [ours]: the spec is silent.

    Attributes
    ----------
    enabled : bool
        Look for them at all.
    explained_margin : float
        A subtask found from the fingers explains a taken (put) region when one of its
        fingertips at the grasp frame (release) comes within this of the region's bounding
        box (in the table plane's frame), horizontally, m; for a taken region, only a grasp
        before the move's end counts (a hand withdrawing over the empty place took nothing).
    reach_margin : float
        A move starts where the hand stopped with a fingertip within this of the region's
        bounding box, horizontally, and no higher above the table than the region's top plus
        this, m (the finger is at the object, not passing over it).
    still_fraction : float
        The hand is still when its speed is at most this fraction of its 99th-percentile
        speed in the recording (the segmentation's ``arrival_speed_fraction``: a hand that
        has arrived, not one slowing down) ...
    noise_factor : float
        ... or at most this many times its 10th-percentile speed (the tracker's noise).
    min_still_s : float
        Shorter still runs are not stops, s ...
    merge_gap_s : float
        ... and runs less than this apart are one (the segmentation's ``run_merge_gap_s``), s.
    top_tolerance : float
        A taken and a put region are one object's when their tops differ by at most this, m
        (a pushed or slid object keeps the face it stands on) ...
    area_ratio : float
        ... and the larger area is at most this many times the smaller.
    min_travel : float
        The fingertip travels at least this far from the grasp to the release, m ...
    min_travel_fraction : float
        ... and at least this fraction of the distance between the regions' centroids (a
        short push leaves two crescents whose centroids lie farther apart than it went) ...
    max_travel_factor : float
        ... and at most this many times that distance plus ``min_travel`` (a finger on the
        object goes where it goes; the centroids of a short push's crescents lie farther
        apart than it went, never nearer) ...
    direction_cos : float
        ... within arccos of this of the direction from the taken to the put region.
    """

    enabled: bool = True
    explained_margin: float = 0.05
    reach_margin: float = 0.02
    still_fraction: float = 0.1
    noise_factor: float = 2.0
    min_still_s: float = 0.1
    merge_gap_s: float = 0.2
    top_tolerance: float = 0.015
    area_ratio: float = 2.0
    min_travel: float = 0.02
    min_travel_fraction: float = 0.5
    max_travel_factor: float = 1.5
    direction_cos: float = 0.7

    def __post_init__(self) -> None:
        for name in ("explained_margin", "reach_margin", "top_tolerance", "min_travel",
                     "min_still_s", "merge_gap_s"):  # fmt: skip
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ConfigError(f"MovesConfig.{name}: expected >= 0, found {v}")
        for name in ("still_fraction", "min_travel_fraction"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v <= 1.0):
                raise ConfigError(f"MovesConfig.{name}: expected in (0, 1], found {v}")
        if not (np.isfinite(self.noise_factor) and self.noise_factor >= 1.0):
            raise ConfigError(f"MovesConfig.noise_factor: expected >= 1, found {self.noise_factor}")
        if not (np.isfinite(self.max_travel_factor) and self.max_travel_factor >= 1.0):
            raise ConfigError(
                f"MovesConfig.max_travel_factor: expected >= 1, found {self.max_travel_factor}"
            )
        if not (np.isfinite(self.area_ratio) and self.area_ratio >= 1.0):
            raise ConfigError(f"MovesConfig.area_ratio: expected >= 1, found {self.area_ratio}")
        if not -1.0 <= self.direction_cos < 1.0:
            raise ConfigError(
                f"MovesConfig.direction_cos: expected in [-1, 1), found {self.direction_cos}"
            )


def _horizontal(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The components of vectors (..., 3) across ``up``."""
    return v - (v @ up)[..., None] * up


def _box_distances(tips_W: np.ndarray, region: Region, plane: TablePlane) -> np.ndarray:
    """Horizontal distances (..., 5) of fingertips (..., 5, 3) to a region's bounding box
    (in the plane's frame), m: 0 inside it."""
    T = plane.T_W_P
    xy = ((tips_W - T[:3, 3]) @ T[:3, :3])[..., :2]
    lo, hi = region.bbox_P[0], region.bbox_P[1]
    out = np.maximum(np.maximum(lo - xy, xy - hi), 0.0)
    return np.linalg.norm(out, axis=-1)


def _explained(
    seg: Segmentation, tips_W, region: Region, plane, margin: float, before: int | None = None
) -> bool:
    """Whether a subtask's grasp (taken region) or release (put region) was at the region;
    with ``before``, only grasps at frames up to it count."""
    frames = [
        s.grasp_frame_index if region.kind == "taken" else s.release_index for s in seg.subtasks
    ]
    frames = [f for f in frames if f is not None and (before is None or f <= before)]
    if not frames:
        return False
    # (any, not min: a frame whose fingertips were not measured must not hide the others)
    return bool((_box_distances(tips_W[np.array(frames)], region, plane) <= margin).any())


def _partner(taken: Region, puts: list[Region], config: MovesConfig) -> Region | None:
    """The put region most like the taken one (same top, similar area), or None."""
    best, key = None, None
    for p in puts:
        ratio = max(p.area, taken.area) / max(min(p.area, taken.area), 1e-12)
        dtop = abs(p.top_height - taken.top_height)
        if ratio <= config.area_ratio and dtop <= config.top_tolerance:
            k = (dtop, ratio)
            if key is None or k < key:
                best, key = p, k
    return best


def _still_runs(speed: np.ndarray, dt: float, config: MovesConfig) -> np.ndarray:
    """Start/end frames (inclusive) of the runs where the hand is still, (m, 2) int."""
    v_still = max(
        config.still_fraction * float(np.percentile(speed, 99.0)),
        config.noise_factor * float(np.percentile(speed, 10.0)),
    )
    runs = true_runs(speed <= v_still, max(int(round(config.merge_gap_s / dt)), 1))
    if runs.size:
        runs = runs[(runs[:, 1] - runs[:, 0] + 1) * dt >= config.min_still_s]
    return runs


def _overlaps(seg: Segmentation, g: int, r: int) -> bool:
    for s in seg.subtasks:
        end = s.release_index if s.release_index is not None else np.inf
        if g <= end and s.grasp_index <= r:
            return True
    return False


def scene_moves(
    profiles: Profiles,
    tips_W: np.ndarray,
    seg: Segmentation,
    regions: tuple[Region, ...] | None,
    plane: TablePlane | None,
    *,
    config: MovesConfig,
) -> tuple[tuple[tuple[int, int], ...], tuple[str, ...]]:
    """(grasp, release) frames of the moves the scene shows and no subtask explains.

    Parameters
    ----------
    profiles : Profiles
        The motion profiles (their speed; without one, nothing is proposed).
    tips_W : (n, 5, 3) float
        Fingertips, world frame, m, on the profiles' timeline.
    seg : Segmentation
        The subtasks found from the fingers.
    regions : tuple of Region or None
        The before/after difference regions (None without both range images).
    plane : TablePlane or None
    config : MovesConfig

    Returns
    -------
    (tuple of (int, int), tuple of str)
        Frame pairs in time order, not overlapping each other or ``seg``'s subtasks, and one
        warning per pair saying why it is a subtask.
    """
    if not config.enabled or not regions or plane is None or profiles.speed is None:
        return (), ()
    tips_W = np.asarray(tips_W, dtype=float)
    n = profiles.t.size
    if tips_W.shape != (n, 5, 3):
        raise GrasptraceError(f"tips_W: expected shape ({n}, 5, 3), found {tips_W.shape}")
    up = np.asarray(plane.normal, dtype=float)
    dt = float(profiles.t[1] - profiles.t[0]) if n > 1 else 1.0
    runs = _still_runs(profiles.speed, dt, config)
    if not runs.size:
        return (), ()
    finite = np.all(np.isfinite(tips_W), axis=(1, 2))
    taken = [r for r in regions if r.kind == "taken"]
    puts = [r for r in regions if r.kind == "put" and not _explained(
        seg, tips_W, r, plane, config.explained_margin)]  # fmt: skip
    pairs: list[tuple[int, int]] = []
    warnings: list[str] = []
    for region in taken:
        put = _partner(region, puts, config)
        if put is None:
            continue
        D = _horizontal(put.centroid_W - region.centroid_W, up)
        dist = float(np.linalg.norm(D))
        if dist <= 0.0:
            continue
        # Where the hand stopped with a fingertip at the object, low enough to touch it.
        starts = runs[:, 0]
        ok = finite[starts]
        d0 = _box_distances(tips_W[starts], region, plane)  # (m, 5)
        h0 = plane.heights(tips_W[starts])  # (m, 5)
        at = (d0 <= config.reach_margin) & (h0 <= region.top_height + config.reach_margin)
        found = None
        for a in np.flatnonzero(ok & at.any(axis=1)):
            k = int(np.argmin(np.where(at[a], d0[a], np.inf)))  # the fingertip at the object
            g = int(starts[a])
            ends = runs[a:, 1]
            disp = _horizontal(tips_W[ends, k] - tips_W[g, k], up)  # (m', 3)
            travel = np.linalg.norm(disp, axis=1)
            cos = (disp @ D) / np.maximum(travel * dist, 1e-12)
            good = (
                finite[ends]
                & (travel >= max(config.min_travel, config.min_travel_fraction * dist))
                & (travel <= config.max_travel_factor * dist + config.min_travel)
                & (cos >= config.direction_cos)
            )
            if not good.any():
                continue
            # The stop whose travel best matches the object's (the hand then left it there).
            miss = np.where(good, np.linalg.norm(disp - D, axis=1), np.inf)
            r = int(ends[int(np.argmin(miss))])
            if _overlaps(seg, g, r) or any(g <= r2 and g2 <= r for g2, r2 in pairs):
                continue
            found = (g, r, k, float(travel[int(np.argmin(miss))]))
            break
        # A grasp found at the object before the move ended took it from there; a later one
        # at the empty place (a hand withdrawing over it) did not.
        if found is None or _explained(seg, tips_W, region, plane, config.explained_margin,
                                       before=found[1]):  # fmt: skip
            continue
        g, r, k, travel = found
        pairs.append((g, r))
        puts.remove(put)  # one object stands there
        t = profiles.t
        warnings.append(
            f"an object moved {dist * 100:.0f} cm on the table (gone at "
            f"{np.round(region.centroid_W, 3).tolist()}, standing at "
            f"{np.round(put.centroid_W, 3).tolist()}) and no grasp found explains it: taken "
            f"as a subtask from {t[g]:.2f} s, where the hand stopped with its "
            f"{('thumb', 'index', 'middle', 'ring', 'little')[k]} tip at it, to {t[r]:.2f} s, "
            f"where it stopped again {travel * 100:.0f} cm on (a push, or a grasp the fingers "
            f"did not show)"
        )
    order = np.argsort([p[0] for p in pairs], kind="stable")
    return tuple(pairs[i] for i in order), tuple(warnings[i] for i in order)
