"""Pass 2: re-orient the measured hand about the tracker sensor (analysis.md section 4).

At the grasp frame the hand is rotated about the pivot (the tracker sensor; the wrist for
keypoint input), ``p' = pivot + R (p - pivot)``, over the 4,161 candidate rotations of
:mod:`grasptrace.rotations`. A candidate is feasible when no object point lies deeper than
``max_penetration`` inside any valid segment. Among feasible candidates the one of least cost
``sum_s w_s * max(d_s, 0)`` is chosen, over the segments ``s`` whose surface distance in the
measured pose is at most ``cost_radius`` (``d_s``: the segment's least surface distance to the
object at the candidate pose). Ties go to the smaller angle, then to the lower candidate index.
If no candidate is feasible the least penetration is chosen, with a warning.

Every candidate is decided (the paper's direct search), with exact bounds that skip work without
changing the answer:

- *Ball culling.* An object point farther than ``rho + r + band`` from a segment's centre
  (``rho`` the bone's or palm's bounding radius about that centre, ``r`` the radius or half
  thickness) has surface distance above ``band``; a k-d tree of the object returns the points
  inside that ball, and only they are evaluated. A least distance found in the ball that is at
  most ``band`` is therefore exact; otherwise it is only known to exceed ``band``.
- *Infeasibility certificates.* Along each axis the candidates are visited by increasing angle;
  the deepest object point of each segment at the previous step is tested first, and a single
  point deeper than ``max_penetration`` proves the candidate infeasible without evaluating it.
- *Branch and bound.* Distances known only to exceed ``band`` are computed against every
  object point only for feasible candidates whose cost lower bound does not exceed the best
  exact cost (and, when nothing is feasible, candidates are evaluated in full only where their
  certified penetration does not exceed the least exact penetration).

All distances come from the same arithmetic (:mod:`grasptrace.proximity` kernels on the same
rotated geometry, computed once), so :func:`reorient` returns exactly what the plain loop
:func:`reorient_brute_force` returns.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasptrace import hand
from grasptrace.errors import ConfigError
from grasptrace.proximity import (
    GeometryInputError,
    _fields,
    _inv_or_zero,
    _palm_tris,
    _segment_arrays,
    _segment_sq,
    _tri_sq,
)
from grasptrace.rotations import CandidateRotations, candidate_set
from grasptrace.transforms import make_transform

__all__ = ["SearchConfig", "Reorientation", "reorient", "reorient_brute_force"]

# Relative safety on ball radii so that rounding can never drop a point on the boundary.
_BALL_SLACK = 1e-9
# Candidates completed per round of the cost branch and bound.
_BATCH = 64
# Absolute slack (m) on bound decisions: a bound decides only when it clears the threshold by
# far more than the rounding of the distances (~1e-16 m); closer cases are evaluated.
_SLACK = 1e-9
# Candidates completed per round of the cost branch and bound.
_BATCH = 64


@dataclass(frozen=True)
class SearchConfig:
    """Parameters of the Pass-2 hand re-orientation.

    Attributes
    ----------
    step_deg : float
        Angular step, degrees [paper: 1.15].
    max_deg : float
        Largest rotation, degrees [paper: 60; 52 steps].
    max_penetration : float
        A candidate is feasible when no object point is deeper than this inside any segment, m
        [ours: the paper says "no interpenetration"].
    cost_radius : float
        Segments whose surface distance in the measured pose is at most this enter the cost, m
        [ours: 2 cm].
    weights : tuple of 16 float, optional
        Per-segment cost weights in SEGMENT_NAMES order; None means hand.SEGMENT_WEIGHTS.
    chunk_elements : int
        Bound on the point-segment distances evaluated in one numpy batch (memory only; the
        result does not depend on it).
    """

    step_deg: float = 1.15
    max_deg: float = 60.0
    max_penetration: float = 0.001
    cost_radius: float = 0.02
    weights: tuple[float, ...] | None = None
    chunk_elements: int = 1_000_000

    def __post_init__(self) -> None:
        for name in ("step_deg", "max_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"SearchConfig.{name} must be positive, found {value!r}")
        for name in ("max_penetration", "cost_radius"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"SearchConfig.{name} must be >= 0 m, found {value!r}")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (16,) or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ConfigError(
                    f"SearchConfig.weights must be 16 finite weights >= 0, found {self.weights!r}"
                )
        if int(self.chunk_elements) < 1000:
            raise ConfigError(
                f"SearchConfig.chunk_elements must be >= 1000, found {self.chunk_elements!r}"
            )

    @property
    def weight_array(self) -> np.ndarray:
        """(16,) float weights."""
        if self.weights is None:
            return np.asarray(hand.SEGMENT_WEIGHTS, dtype=float)
        return np.asarray(self.weights, dtype=float)


@dataclass(frozen=True)
class Reorientation:
    """Result of the Pass-2 search.

    Attributes
    ----------
    R : (3, 3) float
        Chosen rotation (in W, about the pivot).
    axis : (3,) float
        Its unit axis in W; zeros for the identity.
    angle_deg : float
        Its angle, degrees.
    T_W_correction : (4, 4) float
        The rotation about the pivot: corrected points are ``T_W_correction @ p_W``.
    cost_before, cost_after : float
        Weighted distance sum (m) in the measured and the chosen pose.
    penetration_before, penetration_after : float
        Deepest object point inside any segment (m, >= 0) in the measured and the chosen pose.
    feasible : bool
        Whether the chosen pose satisfies the penetration bound.
    n_feasible : int
        Number of feasible candidates.
    warnings : tuple of str
    candidate_index : int
        Index of the chosen candidate in :func:`grasptrace.rotations.candidate_set` order.
    cost_segments : (16,) bool
        Segments in the cost (surface distance <= cost_radius in the measured pose).
    distance_before, distance_after : (16,) float
        Each segment's least surface distance to the object (m) in the measured and the chosen
        pose; +inf for an invalid segment.
    n_evaluated : int
        (candidate, segment) pairs whose least distance was evaluated exactly (the rest were
        decided by bounds or certificates); the brute-force reference reports all valid pairs.
    """

    R: np.ndarray
    axis: np.ndarray
    angle_deg: float
    T_W_correction: np.ndarray
    cost_before: float
    cost_after: float
    penetration_before: float
    penetration_after: float
    feasible: bool
    n_feasible: int
    warnings: tuple[str, ...]
    candidate_index: int
    cost_segments: np.ndarray
    distance_before: np.ndarray
    distance_after: np.ndarray
    n_evaluated: int


class _Problem:
    """Object points and the rotated hand geometry of every candidate (relative to the pivot)."""

    def __init__(self, segments, pivot_W, object_points_W, config: SearchConfig) -> None:
        a, b, radius, palm, valid = _segment_arrays(segments)
        if a.shape[0] != 1:
            raise GeometryInputError(
                f"reorient takes one frame of segments, found n = {a.shape[0]}"
            )
        pivot = np.asarray(pivot_W, dtype=float)
        if pivot.shape != (3,) or not np.all(np.isfinite(pivot)):
            raise GeometryInputError(f"pivot_W must be a finite (3,) point, found {pivot!r}")
        X = np.asarray(object_points_W, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] == 0:
            raise GeometryInputError(
                f"object_points_W must have shape (m, 3) with m >= 1, found {X.shape}"
            )
        if not np.all(np.isfinite(X)):
            raise GeometryInputError("object_points_W must be finite, found NaN or inf")
        self.config = config
        self.pivot = pivot
        self.X = X - pivot
        self.px, self.py, self.pz = (np.ascontiguousarray(self.X[:, k]) for k in range(3))
        self.m = X.shape[0]
        self.valid = valid[0]
        self.radius = np.where(self.valid[1:], radius, 0.0)
        self.h = float(segments.palm_half_thickness) if self.valid[0] else 0.0
        self.w = config.weight_array
        self.cands: CandidateRotations = candidate_set(config.step_deg, config.max_deg)
        self.N = len(self.cands)

        cap_ok = self.valid[1:, None]
        A0 = np.where(cap_ok, a[0], pivot) - pivot
        B0 = np.where(cap_ok, b[0], pivot) - pivot
        P0 = (palm[0] if self.valid[0] else np.broadcast_to(pivot, (4, 3))) - pivot
        G = np.concatenate([A0, B0, P0])  # (34, 3)
        R = self.cands.R
        # Explicit sums (no BLAS) so every candidate's geometry has one fixed rounding.
        Gr = R[:, None, :, 0] * G[None, :, None, 0]
        Gr = Gr + R[:, None, :, 1] * G[None, :, None, 1]
        Gr = Gr + R[:, None, :, 2] * G[None, :, None, 2]
        self.capA = Gr[:, :15]
        capB = Gr[:, 15:30]
        self.capD = capB - self.capA
        d = self.capD
        self.capInv = _inv_or_zero(
            d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2]
        )
        self.capC = 0.5 * (self.capA + capB)
        palm_r = Gr[:, 30:34]
        t1, t2 = _palm_tris(palm_r)
        self.palmT = np.stack([t1, t2], axis=0).transpose(0, 2, 1).copy()  # (2, 25, N)
        self.palmC = palm_r.mean(axis=1)
        half_len = 0.5 * np.linalg.norm(B0 - A0, axis=1)
        palm_rho = np.max(np.linalg.norm(P0 - P0.mean(axis=0), axis=1))
        self.rho = np.concatenate([[palm_rho], half_len]) * (1 + _BALL_SLACK) + 1e-12
        self.rho_r = self.rho + np.concatenate([[self.h], self.radius])
        # Farthest point of each segment's bone or palm from the pivot (bounds motion).
        self.reach = np.concatenate(
            [[np.max(np.linalg.norm(P0, axis=1))],
             np.maximum(np.linalg.norm(A0, axis=1), np.linalg.norm(B0, axis=1))]
        ) * (1 + _BALL_SLACK)  # fmt: skip
        self._tree: cKDTree | None = None

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.X)
        return self._tree

    # ----------------------------------------------------------------- distance evaluation
    def pair_distances(self, J: np.ndarray, S: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Surface distances of (candidate J, segment S, object point idx) triples, flat (p,)."""
        out = np.empty(J.shape[0])
        palm = S == 0
        if np.any(palm):
            j, i = J[palm], idx[palm]
            px, py, pz = self.px[i], self.py[i], self.pz[i]
            sq1 = _tri_sq(px, py, pz, self.palmT[0][:, j])
            sq2 = _tri_sq(px, py, pz, self.palmT[1][:, j])
            out[palm] = np.sqrt(np.minimum(sq1, sq2)) - self.h
        cap = ~palm
        if np.any(cap):
            j, s, i = J[cap], S[cap] - 1, idx[cap]
            a, d = self.capA[j, s], self.capD[j, s]
            sq, _ = _segment_sq(
                self.px[i], self.py[i], self.pz[i],
                a[:, 0], a[:, 1], a[:, 2], d[:, 0], d[:, 1], d[:, 2],
                self.capInv[j, s],
            )  # fmt: skip
            out[cap] = np.sqrt(sq) - self.radius[s]
        return out

    def candidate_distances(self, j: int) -> np.ndarray:
        """All surface distances (16, m) of candidate j (inf for invalid segments)."""
        px, py, pz = self.px, self.py, self.pz
        sq1 = _tri_sq(px, py, pz, _fields(self.palmT[0][:, j], True))
        sq2 = _tri_sq(px, py, pz, _fields(self.palmT[1][:, j], True))
        palm = np.sqrt(np.minimum(sq1, sq2)) - self.h
        a, d = self.capA[j], self.capD[j]
        sq, _ = _segment_sq(
            px, py, pz,
            a[:, 0, None], a[:, 1, None], a[:, 2, None],
            d[:, 0, None], d[:, 1, None], d[:, 2, None],
            self.capInv[j][:, None],
        )  # fmt: skip
        caps = np.sqrt(sq) - self.radius[:, None]
        out = np.concatenate([palm[None], caps])
        out[~self.valid] = np.inf
        return out

    def centres(self, J: np.ndarray, S: np.ndarray) -> np.ndarray:
        """Centres (p, 3) of segments S of candidates J (palm: mean corner; capsule: mid-bone)."""
        return np.where((S == 0)[:, None], self.palmC[J], self.capC[J, np.maximum(S - 1, 0)])

    def centre_bound(self, J: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest-point distance of each pair's centre and the lower bound it gives.

        Every object point q has surface distance >= |q - c| - rho - r, so the least distance
        of the pair is at least ``delta - rho - r``.
        """
        delta, _ = self.tree.query(self.centres(J, S), k=1)
        return delta, delta - self.rho_r[S] - _SLACK

    def exact_eval(
        self, J: np.ndarray, S: np.ndarray, delta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact least distances (and points) of (candidate, segment) pairs.

        The point nearest the centre c (at ``delta``) has surface distance <= delta - r, so the
        least-distance point q* satisfies |q* - c| - rho - r <= delta - r: it lies in the ball
        of radius delta + rho about c, and only that ball's points are evaluated.
        """
        p = J.shape[0]
        dmin = np.full(p, np.inf)
        arg = np.full(p, -1)
        if p == 0:
            return dmin, arg
        radius = (delta + self.rho[S]) * (1 + _BALL_SLACK) + 1e-12
        lists = self.tree.query_ball_point(self.centres(J, S), radius, return_sorted=False)
        lens = np.fromiter(map(len, lists), dtype=np.intp, count=p)
        total = int(lens.sum())
        idx = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=total)
        q = np.repeat(np.arange(p), lens)  # the pair of each (pair, point) triple
        d = np.empty(total)
        per = int(self.config.chunk_elements)
        for start in range(0, total, per):
            sl = slice(start, start + per)
            d[sl] = self.pair_distances(J[q[sl]], S[q[sl]], idx[sl])
        starts = np.cumsum(lens) - lens  # every ball holds the centre's nearest point
        dmin = np.minimum.reduceat(d, starts)
        # First triple of each pair attaining its minimum.
        hit = np.flatnonzero(d == dmin[q])
        first = hit[np.concatenate([[True], q[hit[1:]] != q[hit[:-1]]])]
        arg[q[first]] = idx[first]
        return dmin, arg


def _cost(dmin: np.ndarray, S: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted cost sum_s w_s max(d_s, 0) over cost segments; dmin (..., 16)."""
    return np.sum(np.where(S, w * np.maximum(dmin, 0.0), 0.0), axis=-1)


def _pen(dmin: np.ndarray) -> np.ndarray:
    return np.maximum(0.0, -np.min(dmin, axis=-1))


def _pick(values: np.ndarray, mask: np.ndarray, angle: np.ndarray) -> int:
    """Index of the least value among mask, ties to the smaller angle, then lower index."""
    idx = np.flatnonzero(mask)
    order = np.lexsort((idx, angle[idx], values[idx]))
    return int(idx[order[0]])


def _identity_result(prob: _Problem, d0: np.ndarray, warnings: list[str]) -> Reorientation:
    return _result(prob, 0, d0, d0, np.zeros(16, bool), 0.0, 0.0, True, 1, warnings, 1)


def _result(prob, j, d_before, d_after, S, cost_b, cost_a, feasible, n_feasible, warnings,
            n_eval) -> Reorientation:  # fmt: skip
    R = prob.cands.R[j].copy()
    T = make_transform(R, prob.pivot - R @ prob.pivot)
    return Reorientation(
        R=R,
        axis=prob.cands.axis[j].copy(),
        angle_deg=float(np.rad2deg(prob.cands.angle[j])),
        T_W_correction=T,
        cost_before=float(cost_b),
        cost_after=float(cost_a),
        penetration_before=float(_pen(d_before)),
        penetration_after=float(_pen(d_after)),
        feasible=bool(feasible),
        n_feasible=int(n_feasible),
        warnings=tuple(warnings),
        candidate_index=int(j),
        cost_segments=S.copy(),
        distance_before=d_before.copy(),
        distance_after=d_after.copy(),
        n_evaluated=int(n_eval),
    )


def _prologue(prob: _Problem) -> tuple[np.ndarray, np.ndarray, list[str], bool]:
    """Measured-pose distances, cost segments, warnings, and whether to stop at the identity."""
    d0 = prob.candidate_distances(0).min(axis=1)
    warnings: list[str] = []
    names = hand.SEGMENT_NAMES
    if not prob.valid.all():
        missing = ", ".join(n for n, v in zip(names, prob.valid, strict=True) if not v)
        warnings.append(
            f"segments without geometry (missing keypoints) were left out of the search: {missing}"
        )
    S = prob.valid & (d0 <= prob.config.cost_radius)
    if not prob.valid.any():
        warnings.append("no hand segment has geometry; the hand was not re-oriented")
        return d0, S, warnings, True
    if not S.any():
        warnings.append(
            f"no hand segment is within {prob.config.cost_radius} m of the object in the "
            f"measured pose (nearest {float(np.min(d0)):.4f} m); the hand was not re-oriented"
        )
        return d0, S, warnings, True
    return d0, S, warnings, False


def _infeasible_warning(config: SearchConfig, pen: float) -> str:
    return (
        f"no candidate rotation keeps every object point within {config.max_penetration} m of "
        f"the hand's surface; chose the least penetration ({pen:.4f} m)"
    )


def reorient(
    segments,
    pivot_W: np.ndarray,
    object_points_W: np.ndarray,
    config: SearchConfig = SearchConfig(),
) -> Reorientation:
    """Re-orient the measured hand about the pivot so that it does not penetrate the object.

    Parameters
    ----------
    segments : grasptrace.hand.HandSegments
        One frame (n == 1) of the hand segments in W, metres.
    pivot_W : (3,) float
        The point the hand rotates about (tracker sensor; the wrist for keypoint input), m.
    object_points_W : (m, 3) float
        Object surface points in W, metres, m >= 1.
    config : SearchConfig

    Returns
    -------
    Reorientation
        The identity, with a warning, when no segment is within ``cost_radius`` of the object
        in the measured pose (the caller then reports grasp ``none``) or no segment is valid.
        Invalid segments (missing keypoints) are left out of both the penetration test and the
        cost, with a warning.
    """
    prob = _Problem(segments, pivot_W, object_points_W, config)
    d0, S, warnings, stop = _prologue(prob)
    if stop:
        return _identity_result(prob, d0, warnings)
    cands, N, max_pen, valid = prob.cands, prob.N, config.max_penetration, prob.valid
    n_axes, n_steps = len(cands.axes), cands.n_steps

    # Per candidate and segment: the least distance where known (dval, exact), else a lower
    # bound (lbound); penetration certificates where the candidate was proved infeasible.
    dval = np.full((N, 16), np.inf)
    exact = np.zeros((N, 16), bool)
    lbound = np.full((N, 16), -np.inf)
    proved = np.zeros(N, bool)
    pen_lb = np.zeros(N)
    pen_known = np.zeros(N, bool)  # pen_lb is the exact penetration
    proved[0], pen_lb[0], pen_known[0] = _pen(d0) > max_pen, _pen(d0), True
    dval[0], exact[0], lbound[0] = d0, True, d0
    arg0 = np.where(valid, prob.candidate_distances(0).argmin(axis=1), -1)
    n_eval_pairs = int(valid.sum())

    # Chain state of each axis: the last lower bound of each segment and the step it holds at;
    # the certificate point of each segment (its deepest point when last evaluated).
    ref_lb = np.repeat(d0[None], n_axes, axis=0)
    ref_k = np.zeros((n_axes, 16))
    cert = np.repeat(arg0[None], n_axes, axis=0)
    seg_ids = np.broadcast_to(np.arange(16), (n_axes, 16))
    threshold = -max_pen + _SLACK
    for k in range(1, n_steps + 1):
        J = 1 + np.arange(n_axes) * n_steps + (k - 1)
        jj = np.broadcast_to(J[:, None], (n_axes, 16))
        has = cert >= 0
        dc = np.full((n_axes, 16), np.inf)
        dc[has] = prob.pair_distances(jj[has], seg_ids[has], cert[has])
        bad = np.min(dc, axis=1) < -max_pen
        proved[J[bad]] = True
        pen_lb[J[bad]] = -np.min(dc[bad], axis=1)
        # Lipschitz bound: a rotation by n more steps moves every point of segment s by at
        # most 2 sin(n step / 2) |x|_max, and its least distance by no more.
        lb = ref_lb - 2.0 * np.sin(0.5 * (k - ref_k) * cands.step) * prob.reach - _SLACK
        need = valid[None, :] & ~bad[:, None] & (lb < threshold)
        r, s = np.nonzero(need)
        lb_k = np.where(valid[None, :], lb, np.inf)
        if r.size:
            delta, lbc = prob.centre_bound(J[r], s)
            ref_lb[r, s], ref_k[r, s], lb_k[r, s] = lbc, k, lbc
            close = lbc < threshold
            r, s, delta = r[close], s[close], delta[close]
            n_eval_pairs += r.size
            dm, ar = prob.exact_eval(J[r], s, delta)
            dval[J[r], s], exact[J[r], s] = dm, True
            lb_k[r, s] = ref_lb[r, s] = dm
            cert[r, s] = ar
            deep = dm < -max_pen
            if np.any(deep):
                # Found by evaluation: every other segment is certified shallower than
                # max_pen, so this penetration is the candidate's exact one.
                depth = np.zeros(n_axes)
                np.maximum.at(depth, r[deep], -dm[deep])
                hit = depth > 0
                proved[J[hit]] = True
                pen_lb[J[hit]] = depth[hit]
                pen_known[J[hit]] = True
        lbound[J] = lb_k

    feasible = ~proved
    n_feasible = int(feasible.sum())
    angle = cands.angle

    def complete(rows: np.ndarray, mask: np.ndarray) -> int:
        """Make the distances of candidates ``rows`` on segments ``mask`` exact."""
        r, s = np.nonzero((~exact[rows]) & mask[None, :])
        Jr = rows[r]
        delta, _ = prob.centre_bound(Jr, s)
        dval[Jr, s], _ = prob.exact_eval(Jr, s, delta)
        exact[Jr, s] = True
        return r.size

    if n_feasible:
        while True:
            lb_cost = _cost(np.where(exact, dval, lbound), S, prob.w) - _SLACK
            exact_cost = np.all(exact | ~S[None, :], axis=1)
            known = feasible & exact_cost
            best = np.min(_cost(dval[known], S, prob.w)) if known.any() else np.inf
            need = np.flatnonzero(feasible & ~exact_cost & (lb_cost <= best))
            if need.size == 0:
                break
            # The most promising first: a good exact cost early prunes the rest.
            need = need[np.argsort(lb_cost[need], kind="stable")[:_BATCH]]
            n_eval_pairs += complete(need, S)
        cost = np.where(
            feasible & np.all(exact | ~S[None, :], axis=1), _cost(dval, S, prob.w), np.inf
        )
        j = _pick(cost, feasible, angle)
        complete(np.array([j]), valid)
        return _result(prob, j, d0, dval[j], S, _cost(d0, S, prob.w), cost[j], True, n_feasible,
                       warnings, n_eval_pairs)  # fmt: skip

    # Nothing feasible: the least penetration. Where a certificate proved a candidate
    # infeasible only a lower bound is known; those that could still beat (or tie) the least
    # exact penetration are evaluated.
    pen = np.where(pen_known, pen_lb, np.inf)
    while True:
        best = np.min(pen[pen_known])
        need = np.flatnonzero(~pen_known & (pen_lb <= best))
        if need.size == 0:
            break
        n_eval_pairs += complete(need, valid)
        pen[need] = _pen(dval[need])
        pen_known[need] = True
    j = _pick(pen, pen_known, angle)
    complete(np.array([j]), valid)
    warnings.append(_infeasible_warning(config, float(pen[j])))
    return _result(prob, j, d0, dval[j], S, _cost(d0, S, prob.w), _cost(dval[j], S, prob.w),
                   False, 0, warnings, n_eval_pairs)  # fmt: skip


def reorient_brute_force(
    segments,
    pivot_W: np.ndarray,
    object_points_W: np.ndarray,
    config: SearchConfig = SearchConfig(),
) -> Reorientation:
    """The same search as :func:`reorient`, as a plain loop over candidates and all points.

    The reference implementation: every candidate's 16 x m distances are evaluated. Slow (tens
    of times slower than :func:`reorient`); for tests and benchmarks.
    """
    prob = _Problem(segments, pivot_W, object_points_W, config)
    d0, S, warnings, stop = _prologue(prob)
    if stop:
        return _identity_result(prob, d0, warnings)
    dmin = np.empty((prob.N, 16))
    for j in range(prob.N):
        dmin[j] = prob.candidate_distances(j).min(axis=1)
    pen = _pen(dmin)
    feasible = pen <= config.max_penetration
    cost = _cost(dmin, S, prob.w)
    angle = prob.cands.angle
    if feasible.any():
        j = _pick(cost, feasible, angle)
        return _result(prob, j, d0, dmin[j], S, cost[0], cost[j], True, int(feasible.sum()),
                       warnings, prob.N * int(prob.valid.sum()))  # fmt: skip
    j = _pick(pen, np.ones(prob.N, bool), angle)
    warnings.append(_infeasible_warning(config, float(pen[j])))
    return _result(
        prob,
        j,
        d0,
        dmin[j],
        S,
        cost[0],
        cost[j],
        False,
        0,
        warnings,
        prob.N * int(prob.valid.sum()),
    )
