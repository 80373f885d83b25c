"""Pass 2: re-orient the measured hand about the tracker sensor (analysis.md section 4).

At the grasp frame the hand is rotated about the pivot (the tracker sensor; the wrist for
keypoint input), ``p' = pivot + R (p - pivot)``, over the 4,161 candidate rotations of
:mod:`grasptrace.rotations`. A candidate is feasible when no object point lies deeper than
``max_penetration`` inside any valid segment. Among feasible candidates the one of least cost
``sum_s w_s * max(d_s, 0)`` is chosen, over the segments ``s`` whose surface distance in the
measured pose is at most ``cost_radius`` (optionally plus that pose's deepest penetration
[ours]; ``d_s`` is the segment's least surface distance to the object at the candidate pose).
Ties go to the smaller angle, then to the lower candidate index. If no candidate is feasible
the least penetration is chosen, with a warning. [ours] When no candidate up to
``squeeze_angle_deg`` meets ``max_penetration`` (the measured fingers squeeze the object,
which no rotation undoes), the search is repeated with the bound raised to the least
penetration among them plus ``squeeze_margin``; that least penetration is found exactly with
the same bounds. Where a small rotation is feasible this costs nothing.

Every candidate is decided (the paper's direct search), with exact bounds that skip work without
changing the answer. For a pair (candidate, segment) with least surface distance d:

- *Culling balls.* A segment is covered by pieces (the palm's two triangles; each bone cut into
  pieces of half length <= ``_PIECE_RHO``), piece i within ``rho_i`` of its centre ``c_i``.
  An object point q has surface distance >= |q - c_i| - rho_i - r for the piece holding its
  nearest segment point, so every point within ``band`` of the surface lies in one of the
  balls of radius ``band + rho_i + r``; the least distance v over those points is exact when
  v <= band, and otherwise d > band.
- *Nearest-point bounds.* ``min_i (delta_i - rho_i - r) <= d`` with ``delta_i`` the distance
  of the object point nearest ``c_i`` (k-d tree); that point's exact distance is >= d.
- *Axis chains.* Along each axis the candidates are visited by increasing angle. A rotation by
  n more steps about axis u moves the segment by at most ``2 sin(n step / 2) perp``, ``perp``
  the largest distance of its vertices from the axis line, and d by no more (a Lipschitz
  bound). Each chain keeps, per segment, a seed (its nearest point when last evaluated: an
  upper bound, and a single point deeper than ``max_penetration`` proves the candidate
  infeasible) and a pool: the points of a culling ball queried with a margin, which still holds
  every point within ``band - move`` of the surface after the segment moved by ``move``, so
  the next steps are evaluated on it without a new query.
- Feasibility: a segment is evaluated only where its Lipschitz bound does not clear
  ``-max_penetration``; each evaluation gives d exactly or certifies it above the threshold.
- *Branch and bound* on the cost: candidates whose cost lower bound exceeds the least upper
  bound (seed distances) are discarded; the others' bounds are tightened (centre, then pieces)
  and the remaining ones evaluated exactly, the most promising first. When nothing is
  feasible, candidates whose certified penetration does not exceed the least exact penetration
  are evaluated in full.

All distances come from the same arithmetic (:mod:`grasptrace.proximity` kernels on the same
rotated geometry, computed once), so :func:`reorient` returns exactly what the plain loop
:func:`reorient_brute_force` returns; every bound is applied with a slack far above rounding.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from grasptrace import hand
from grasptrace.correction import CorrectionConfig, estimate_correction
from grasptrace.errors import ConfigError
from grasptrace.proximity import (
    _inv_or_zero,
    _palm_tris,
    _segment_sq,
    _tri_sq,
    one_frame_inputs,
)
from grasptrace.reorientation import Reorientation
from grasptrace.rotations import CandidateRotations, candidate_set
from grasptrace.transforms import make_transform

__all__ = ["SearchConfig", "Reorientation", "reorient", "reorient_brute_force"]

#: Values of SearchConfig.reorient.
REORIENT_METHODS = ("paper", "estimate")
# Relative safety on ball radii so that rounding can never drop a point on the boundary.
_BALL_SLACK = 1e-9
# Absolute slack (m) on bound decisions: a bound decides only when it clears the threshold by
# far more than the rounding of the distances (~1e-16 m); closer cases are evaluated.
_SLACK = 1e-9
# Candidates completed per round of the cost branch and bound.
_BATCH = 64
# Along the axis chains, cost segments are certified above this distance (m) (known exactly
# below it), the others above -max_penetration; an evaluation certifies a band (m) above that
# so that the chain's Lipschitz bound holds for a few steps after it. Speed only: the answer
# does not depend on them.
_COST_BAND = 0.0
_COST_HEADROOM = 0.003
_FEAS_HEADROOM = 0.003
# Half length (m) of the bone pieces the culling balls are centred on.
_PIECE_RHO = 0.01
# A chain's point pool is queried with a margin for this many steps of rotation.
_POOL_STEPS = 3
# Triples evaluated per numpy batch (cache-sized).
_CHUNK = 16384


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
        [ours: 1 cm, the paper's contact tolerance; analysis.md says 2 cm, but segments 1-2 cm
        off are digits held clear of the object, and pulling them in makes false contacts. The
        pipeline falls back to 2 cm where 1 cm leaves a held object's grasp unnamed:
        ``GraspConfig.retry_unknown_radius``. Measurements: BENCHMARKS.md, "Pass-2 search
        parameters"].
    widen_by_penetration : bool
        The cost radius grows by the measured pose's deepest penetration [ours: the tracker
        error that pushed a finger that deep may have moved the opposing thumb as far away.
        Off by default: it traded leaf accuracy for power/precision (BENCHMARKS.md)].
    squeeze_angle_deg : float
        When no candidate rotation up to this angle keeps every object point within
        ``max_penetration`` of the hand's surface, the bound is raised to the least
        penetration among them plus ``squeeze_margin``, degrees; 0 keeps the paper's fixed
        bound [ours: 12°, the largest tracker error expected. A glove that reads the fingers
        a few degrees too closed squeezes the object from both sides by 2-5 mm, which no
        rotation undoes; with the fixed bound the search turned the hand far until fingers
        slipped off the object (BENCHMARKS.md)].
    squeeze_margin : float
        See ``squeeze_angle_deg``, m.
    weights : tuple of 16 float, optional
        Per-segment cost weights in SEGMENT_NAMES order; None means hand.SEGMENT_WEIGHTS.
    chunk_elements : int
        Bound on the point-segment distances evaluated in one numpy batch (memory only; the
        result does not depend on it).
    reorient : str
        The Pass-2 method: ``"estimate"``, an estimate of the tracker's orientation error
        (:mod:`grasptrace.correction`) [ours, the default], or ``"paper"``, the spec's
        direct search over the 4,161 candidates (this module). The estimate became the
        default when it was ahead on every fresh suite of the seventh session of issue 16
        (BENCHMARKS.md): leaf 91.2 % against 86.0 % under the paper's penetrating tracker
        error, 92.4 % against 88.5 % near metal, 95 % against 89 % on the mixed suite, the
        paper's cylinder and stick alike, and the hand nearer its true orientation.
    estimate_prior_deg, estimate_max_deg, estimate_contact_radius, estimate_penetration_scale, \
estimate_after_weight, estimate_after_scale
        With ``reorient = "estimate"``: the fields of
        :class:`grasptrace.correction.CorrectionConfig` of those names (without the prefix).
    """

    step_deg: float = 1.15
    max_deg: float = 60.0
    max_penetration: float = 0.001
    cost_radius: float = 0.01
    widen_by_penetration: bool = False
    squeeze_angle_deg: float = 12.0
    squeeze_margin: float = 0.0005
    weights: tuple[float, ...] | None = None
    chunk_elements: int = 1_000_000
    reorient: str = "estimate"
    estimate_prior_deg: float = CorrectionConfig.prior_deg
    estimate_max_deg: float = CorrectionConfig.max_deg
    estimate_contact_radius: float = CorrectionConfig.contact_radius
    estimate_penetration_scale: float = CorrectionConfig.penetration_scale
    estimate_after_weight: float = CorrectionConfig.after_weight
    estimate_after_scale: float = CorrectionConfig.after_scale

    def __post_init__(self) -> None:
        if self.reorient not in REORIENT_METHODS:
            raise ConfigError(
                f"SearchConfig.reorient must be one of {REORIENT_METHODS}, found {self.reorient!r}"
            )
        for name in ("step_deg", "max_deg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"SearchConfig.{name} must be positive, found {value!r}")
        for name in ("max_penetration", "cost_radius", "squeeze_angle_deg", "squeeze_margin"):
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
    def correction(self) -> CorrectionConfig:
        """The estimate's parameters (``reorient = "estimate"``)."""
        return CorrectionConfig(
            prior_deg=self.estimate_prior_deg,
            max_deg=self.estimate_max_deg,
            contact_radius=self.estimate_contact_radius,
            penetration_scale=self.estimate_penetration_scale,
            max_penetration=self.max_penetration,
            after_weight=self.estimate_after_weight,
            after_scale=self.estimate_after_scale,
        )

    @property
    def weight_array(self) -> np.ndarray:
        """(16,) float weights."""
        if self.weights is None:
            return np.asarray(hand.SEGMENT_WEIGHTS, dtype=float)
        return np.asarray(self.weights, dtype=float)


class _Problem:
    """Object points and the rotated hand geometry of every candidate (relative to the pivot)."""

    def __init__(self, segments, pivot_W, object_points_W, config: SearchConfig) -> None:
        a, b, radius, palm, valid, pivot, X = one_frame_inputs(
            segments, pivot_W, object_points_W, who="reorient"
        )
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
        half_len = 0.5 * np.linalg.norm(B0 - A0, axis=1)
        palm_mean = P0.mean(axis=0)
        palm_rho = np.max(np.linalg.norm(P0 - palm_mean, axis=1))
        self.rho = np.concatenate([[palm_rho], half_len]) * (1 + _BALL_SLACK) + 1e-12
        self.rho_r = self.rho + np.concatenate([[self.h], self.radius])
        # Culling pieces: the palm's two triangles and each bone cut into pieces of half
        # length <= _PIECE_RHO. Every point of a segment lies within its piece's rho of the
        # piece's centre, so the union of the pieces' balls of radius band + rho + r holds
        # every object point within band of the segment's surface.
        tri = (P0[[0, 1, 2]], P0[[0, 2, 3]])
        tri_mean = np.stack([t.mean(axis=0) for t in tri])
        tri_rho = [
            np.max(np.linalg.norm(t - m, axis=1)) for t, m in zip(tri, tri_mean, strict=True)
        ]
        n_cut = np.maximum(1, np.ceil(half_len / _PIECE_RHO)).astype(int)
        cap_of = np.repeat(np.arange(15), n_cut)
        frac = np.arange(cap_of.shape[0]) - np.repeat(np.cumsum(n_cut) - n_cut, n_cut) + 0.5
        frac = frac / n_cut[cap_of]
        pieces0 = A0[cap_of] + frac[:, None] * (B0 - A0)[cap_of]
        pseg = np.concatenate([[0, 0], cap_of + 1])
        prho = np.concatenate([tri_rho, half_len[cap_of] / n_cut[cap_of]])
        self.piece_rho_r = (prho * (1 + _BALL_SLACK) + 1e-12) + (self.rho_r - self.rho)[pseg]
        self.seg_pieces = np.bincount(pseg, minlength=16)
        self.seg_first = np.cumsum(self.seg_pieces) - self.seg_pieces

        # Every candidate's geometry, computed once and shared by every evaluation (and by the
        # brute-force reference): bone ends, palm corners, segment centres, piece centres.
        G = np.concatenate(
            [A0, B0, P0, palm_mean[None], 0.5 * (A0 + B0), tri_mean, pieces0]
        )  # (50 + n_pieces, 3)
        # Component-major (3, N, 50 + n_pieces): component c of every candidate's geometry is
        # one matrix product R[:, c, :] @ G^T, and the per-triple gathers below read
        # contiguous components.
        Gc = np.matmul(self.cands.R.transpose(1, 0, 2), G.T)
        # Bones: start a, direction d = b - a, 1 / |d|^2, flat (index j * 15 + s - 1).
        cap = np.empty((7, self.N, 15))
        cap[:3] = Gc[:, :, :15]
        np.subtract(Gc[:, :, 15:30], cap[:3], out=cap[3:6])
        dx, dy, dz = cap[3], cap[4], cap[5]
        cap[6] = _inv_or_zero(dx * dx + dy * dy + dz * dz)
        self._cap = cap.reshape(7, -1)
        self._centre = Gc[:, :, 34:50]  # (3, N, 16): palm's mean corner, bones' middles
        self._piece = Gc[:, :, 50:]  # (3, N, n_pieces): the palm's two triangles, bone pieces
        self._X3 = np.ascontiguousarray(self.X.T)  # (3, m)
        palm_r = np.moveaxis(Gc[:, :, 30:34], 0, -1)  # (N, 4, 3)
        t1, t2 = _palm_tris(palm_r)
        # (25, 2, N): both triangles' fields, so that one kernel call serves both.
        self.palmT = np.stack([t1.T, t2.T], axis=1)
        # Per axis and segment: the largest distance of the bone's ends (the palm's corners)
        # from the axis line through the pivot. A rotation by t about that axis moves every
        # point of the segment by at most 2 sin(t / 2) times it (distance to a line is convex,
        # so its maximum over a segment or quadrilateral is at a vertex).
        u = self.cands.axes  # (n_axes, 3)

        def perp(v: np.ndarray) -> np.ndarray:  # v (k, 3) -> (n_axes, k)
            along = u @ v.T
            off = v[None, :, :] - along[:, :, None] * u[:, None, :]
            return np.linalg.norm(off, axis=-1)

        cap_perp = np.maximum(perp(A0), perp(B0))
        palm_perp = np.max(perp(P0), axis=1, keepdims=True)
        self.perp = np.concatenate([palm_perp, cap_perp], axis=1) * (1 + _BALL_SLACK) + 1e-12
        self._tree: cKDTree | None = None

    @property
    def capA(self) -> np.ndarray:
        """(N, 15, 3) bone start points of every candidate (relative to the pivot)."""
        return self._cap[:3].reshape(3, self.N, 15).transpose(1, 2, 0)

    @property
    def capD(self) -> np.ndarray:
        """(N, 15, 3) bone directions (end - start) of every candidate."""
        return self._cap[3:6].reshape(3, self.N, 15).transpose(1, 2, 0)

    def centres(self, J: np.ndarray, S: np.ndarray) -> np.ndarray:
        """(p, 3) segment centres of pairs (candidate J, segment S)."""
        return np.stack([self._centre[c][J, S] for c in range(3)], axis=-1)

    def pieces(self, J: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(p, 3) culling-piece centres of pairs (candidate J, piece P)."""
        return np.stack([self._piece[c][J, P] for c in range(3)], axis=-1)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.X, leafsize=32)  # faster ball queries than 16
        return self._tree

    # ----------------------------------------------------------------- distance evaluation
    def pair_distances(self, J: np.ndarray, S: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Surface distances of (candidate J, segment S, object point idx) triples, flat (p,)."""
        out = np.empty(J.shape[0])
        palm = S == 0
        n_palm = int(np.count_nonzero(palm))
        if n_palm:
            j, i = J[palm], idx[palm]
            px, py, pz = self.px[i], self.py[i], self.pz[i]
            sq = _tri_sq(px, py, pz, self.palmT[:, :, j])  # (2, p)
            out[palm] = np.sqrt(np.minimum(sq[0], sq[1])) - self.h
        if n_palm < J.shape[0]:
            if n_palm:
                cap = ~palm
                J, S, idx = J[cap], S[cap], idx[cap]
            s = S - 1
            ax, ay, az, dx, dy, dz, inv = np.take(self._cap, J * 15 + s, axis=1)
            px, py, pz = np.take(self._X3, idx, axis=1)
            sq, _ = _segment_sq(px, py, pz, ax, ay, az, dx, dy, dz, inv)
            d = np.sqrt(sq, out=sq)
            d -= self.radius[s]
            if n_palm:
                out[cap] = d
            else:
                out = d
        return out

    def candidate_distances(self, j: int) -> np.ndarray:
        """All surface distances (16, m) of candidate j (inf for invalid segments)."""
        px, py, pz = self.px, self.py, self.pz
        sq2 = _tri_sq(px, py, pz, self.palmT[:, :, j, None])  # (2, m)
        palm = np.sqrt(np.minimum(sq2[0], sq2[1])) - self.h
        ax, ay, az, dx, dy, dz, inv = self._cap[:, j * 15 : (j + 1) * 15, None]
        sq, _ = _segment_sq(px, py, pz, ax, ay, az, dx, dy, dz, inv)
        caps = np.sqrt(sq) - self.radius[:, None]
        out = np.concatenate([palm[None], caps])
        out[~self.valid] = np.inf
        return out

    def centre_bound(self, J: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of each pair's least distance from its centre's nearest point.

        Every object point q has surface distance >= |q - c| - rho - r, so the least distance
        of the pair is at least ``delta - rho - r`` (``delta`` the distance of the point
        nearest the centre c); that point's exact distance is an upper bound.
        """
        lb, i = self._centre_nearest(J, S)
        return lb, self.pair_distances(J, S, i)

    def centre_lower(self, J: np.ndarray, S: np.ndarray) -> np.ndarray:
        """The lower bound of :meth:`centre_bound` alone (no distance evaluated)."""
        return self._centre_nearest(J, S)[0]

    def _centre_nearest(self, J: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each pair's centre lower bound and the object point nearest its centre."""
        delta, i = self.tree.query(self.centres(J, S), k=1)
        return delta - self.rho_r[S] - _SLACK, i

    def piece_bound(self, J: np.ndarray, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`centre_bound`, from the nearest points of the segment's culling pieces.

        A point's nearest point on the segment lies in some piece, within that piece's rho of
        its centre; so the least distance is at least ``min_i (delta_i - rho_i - r)``.
        """
        p = J.shape[0]
        n = self.seg_pieces[S]
        rows = np.repeat(np.arange(p), n)
        first = np.cumsum(n) - n
        pid = np.repeat(self.seg_first[S] - first, n) + np.arange(rows.shape[0])
        delta, i = self.tree.query(self.pieces(J[rows], pid), k=1)
        lb = np.minimum.reduceat(delta - self.piece_rho_r[pid], first) - _SLACK
        up = np.minimum.reduceat(self.pair_distances(J[rows], S[rows], i), first)
        return lb, up

    def ball_points(self, J: np.ndarray, S: np.ndarray, band: np.ndarray):
        """Object points that can lie within ``band`` of each pair's segment surface.

        The points within ``band + rho + r`` of the segment's culling pieces (duplicates
        possible). Returns flat indices (t,), pair after pair, and their counts (p,).
        """
        p = J.shape[0]
        if p == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        n = self.seg_pieces[S]
        rows = np.repeat(np.arange(p), n)
        first = np.cumsum(n) - n
        pid = np.repeat(self.seg_first[S] - first, n) + np.arange(rows.shape[0])
        radius = (band[rows] + self.piece_rho_r[pid]) * (1 + _BALL_SLACK) + 1e-12
        lists = self.tree.query_ball_point(
            self.pieces(J[rows], pid), np.maximum(radius, 0.0), return_sorted=False
        )
        lens_rows = np.fromiter(map(len, lists), dtype=np.intp, count=rows.shape[0])
        idx = np.fromiter(
            itertools.chain.from_iterable(lists), dtype=np.intp, count=int(lens_rows.sum())
        )
        return idx, np.add.reduceat(lens_rows, first)

    def list_eval(
        self, J: np.ndarray, S: np.ndarray, idx: np.ndarray, lens: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Least distance of each pair over its listed object points.

        Parameters
        ----------
        J, S : (p,) int
            Candidates and segments.
        idx : (t,) int
            Object points, pair after pair (``lens[i]`` of them for pair i).
        lens : (p,) int

        Returns
        -------
        v : (p,) float
            Least surface distance over the listed points, m; +inf for an empty list.
        arg : (p,) int
            Object point attaining it (the first listed), -1 for an empty list.
        """
        p = J.shape[0]
        v = np.full(p, np.inf)
        arg = np.full(p, -1)
        total = idx.shape[0]
        if total == 0:
            return v, arg
        q = np.repeat(np.arange(p), lens)  # the pair of each (pair, point) triple
        d = np.empty(total)
        per = min(int(self.config.chunk_elements), _CHUNK)
        Jq, Sq = J[q], S[q]
        for start in range(0, total, per):
            sl = slice(start, start + per)
            d[sl] = self.pair_distances(Jq[sl], Sq[sl], idx[sl])
        nz = lens > 0
        starts = (np.cumsum(lens) - lens)[nz]
        v[nz] = np.minimum.reduceat(d, starts)
        # First triple of each pair attaining its minimum.
        hit = np.flatnonzero(d == v[q])
        first = hit[np.concatenate([[True], q[hit[1:]] != q[hit[:-1]]])]
        arg[q[first]] = idx[first]
        return v, arg

    def ball_eval(
        self, J: np.ndarray, S: np.ndarray, band: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Least distance over the object points that can lie within ``band`` of each pair.

        An object point q with surface distance <= band lies within ``band + rho + r`` of the
        centre of one of the segment's culling pieces; those points are found with the k-d tree
        and evaluated. The returned
        least distance v (over those points; +inf if none) is therefore exact where
        ``v <= band``; otherwise the pair's least distance exceeds ``band``.

        Returns
        -------
        v : (p,) float
        arg : (p,) int
            Object point attaining v (first in ball order), -1 where the ball is empty.
        """
        idx, lens = self.ball_points(J, S, band)
        return self.list_eval(J, S, idx, lens)

    def exact_eval(
        self, J: np.ndarray, S: np.ndarray, upper: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact least distances (and points) of pairs, given upper bounds of them.

        ``upper`` must be at least each pair's least distance (e.g. one object point's exact
        distance): every point that can attain it lies in the ball of :meth:`ball_eval`. Pairs
        whose ball (by rounding) misses it are evaluated against every object point.
        """
        v, arg = self.ball_eval(J, S, upper)
        miss = np.flatnonzero(~(v <= upper))
        for k in miss:  # never in practice: a safety net, not a hot path
            dk = self.pair_distances(
                np.full(self.m, J[k]), np.full(self.m, S[k]), np.arange(self.m)
            )
            arg[k] = int(np.argmin(dk))
            v[k] = dk[arg[k]]
        return v, arg


class _Pools:
    """Point pools of the axis chains (one per axis and segment), stored flat.

    Pool i holds every object point within ``band[i]`` of the segment's surface at step
    ``k[i]`` (:meth:`_Problem.ball_points`); after a rotation that moves the segment by at most
    ``move`` it still holds every point within ``band[i] - move`` of it.
    """

    def __init__(self, n: int) -> None:
        self.start = np.zeros(n, np.intp)
        self.len = np.zeros(n, np.intp)
        self.k = np.zeros(n)
        self.band = np.full(n, -np.inf)
        self.buf = np.empty(1 << 14, np.intp)
        self.used = 0

    def store(self, ids: np.ndarray, idx: np.ndarray, lens: np.ndarray, k: int, band: np.ndarray):
        total = idx.shape[0]
        if self.used + total > self.buf.shape[0]:
            grown = np.empty(max(2 * self.buf.shape[0], self.used + total), np.intp)
            grown[: self.used] = self.buf[: self.used]
            self.buf = grown
        self.buf[self.used : self.used + total] = idx
        self.start[ids] = self.used + np.cumsum(lens) - lens
        self.len[ids], self.k[ids], self.band[ids] = lens, k, band
        self.used += total

    def gather(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pools of ``ids``, pool after pool (flat indices), and their sizes."""
        lens = self.len[ids]
        offset = np.repeat(self.start[ids] - (np.cumsum(lens) - lens), lens)
        return self.buf[offset + np.arange(offset.shape[0])], lens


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
    return _result(
        prob, 0, d_before=d0, d_after=d0, cost_segments=np.zeros(16, bool), cost_before=0.0,
        cost_after=0.0, feasible=True, n_feasible=1, warnings=warnings, n_evaluated=1,
        bound=prob.config.max_penetration,
    )  # fmt: skip


def _result(
    prob, j, *, d_before, d_after, cost_segments, cost_before, cost_after, feasible, n_feasible,
    warnings, n_evaluated, bound,
) -> Reorientation:  # fmt: skip
    """Candidate ``j`` of ``prob`` as a :class:`Reorientation` (distances (16,) in m)."""
    R = prob.cands.R[j].copy()
    T = make_transform(R, prob.pivot - R @ prob.pivot)
    return Reorientation(
        R=R,
        axis=prob.cands.axis[j].copy(),
        angle_deg=float(np.rad2deg(prob.cands.angle[j])),
        T_W_correction=T,
        cost_before=float(cost_before),
        cost_after=float(cost_after),
        penetration_before=float(_pen(d_before)),
        penetration_after=float(_pen(d_after)),
        feasible=bool(feasible),
        n_feasible=int(n_feasible),
        warnings=tuple(warnings),
        candidate_index=int(j),
        cost_segments=cost_segments.copy(),
        distance_before=d_before.copy(),
        distance_after=d_after.copy(),
        n_evaluated=int(n_evaluated),
        penetration_bound=float(bound),
    )


def _squeeze_bound(least: float, config: SearchConfig, warnings: list[str]) -> float:
    """The feasibility bound given the least penetration within ``squeeze_angle_deg``."""
    if config.squeeze_angle_deg <= 0 or least <= config.max_penetration:
        return config.max_penetration
    bound = least + config.squeeze_margin
    warnings.append(
        f"no rotation up to {config.squeeze_angle_deg:g}° keeps the object within "
        f"{config.max_penetration * 1000:.1f} mm of the hand's surface (least "
        f"{least * 1000:.1f} mm: the measured fingers squeeze it); the penetration bound was "
        f"raised to {bound * 1000:.1f} mm"
    )
    return bound


def _small(angle: np.ndarray, config: SearchConfig) -> np.ndarray:
    """Which candidates (by angle, rad) turn by at most ``squeeze_angle_deg``."""
    return angle <= np.radians(config.squeeze_angle_deg) + 1e-12


def _least_small_penetration(prob: _Problem) -> float:
    """Exact least penetration among the candidates up to ``squeeze_angle_deg``."""
    small = np.flatnonzero(_small(prob.cands.angle, prob.config))
    segs = np.flatnonzero(prob.valid)
    J, S = np.repeat(small, segs.size), np.tile(segs, small.size)
    # Only pairs whose centre bound allows a point inside the segment can penetrate; for
    # those the points within 0 of the surface are evaluated exactly (ball_eval, band 0).
    lb, _ = prob.centre_bound(J, S)
    v = np.full(J.shape[0], np.inf)
    close = np.flatnonzero(lb < 0.0)
    if close.size:
        v[close], _ = prob.ball_eval(J[close], S[close], np.zeros(close.size))
    depth = np.maximum(0.0, -v).reshape(small.size, segs.size).max(axis=1)
    return float(depth.min())


def _prologue(
    prob: _Problem, touched: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], bool]:
    """Measured-pose distances and their points, cost segments, warnings, and whether to stop
    at the identity."""
    dist0 = prob.candidate_distances(0)
    d0 = dist0.min(axis=1)
    arg0 = np.where(prob.valid, dist0.argmin(axis=1), -1)
    warnings: list[str] = []
    names = hand.SEGMENT_NAMES
    if not prob.valid.all():
        missing = ", ".join(n for n, v in zip(names, prob.valid, strict=True) if not v)
        warnings.append(
            f"segments without geometry (missing keypoints) were left out of the search: {missing}"
        )
    radius = prob.config.cost_radius
    if prob.config.widen_by_penetration:
        radius += float(_pen(d0))  # invalid segments are at +inf
    S = prob.valid & (d0 <= radius)
    if not prob.valid.any():
        warnings.append("no hand segment has geometry; the hand was not re-oriented")
        return d0, arg0, S, warnings, True
    if not S.any() and touched:
        # [ours] The object moved with the hand, so the hand touched it: the segments nearest
        # it (within cost_radius of the nearest) are drawn to it.
        near = float(np.min(d0[prob.valid]))
        S = prob.valid & (d0 <= near + prob.config.cost_radius)
        warnings.append(
            f"no hand segment is within {prob.config.cost_radius} m of the object in the "
            f"measured pose (nearest {near:.4f} m), but the object moved with the hand: the "
            "nearest segments were drawn to it"
        )
    if not S.any():
        warnings.append(
            f"no hand segment is within {prob.config.cost_radius} m of the object in the "
            f"measured pose (nearest {float(np.min(d0)):.4f} m); the hand was not re-oriented"
        )
        return d0, arg0, S, warnings, True
    return d0, arg0, S, warnings, False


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
    touched: bool = False,
    *,
    hold=None,
    after=None,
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
    touched : bool
        The hand is known to touch the object (it moved with the hand): when no segment is
        within ``cost_radius`` in the measured pose, the segments within ``cost_radius`` of the
        nearest one enter the cost instead [ours].
    hold : grasptrace.hand.HandSegments, optional
        More frames of the hold for ``reorient = "estimate"`` (see
        :func:`grasptrace.correction.estimate_correction`); the paper's search uses the one
        frame and ignores them.
    after : grasptrace.correction.AfterEvidence, optional
        The pose after the task, for ``reorient = "estimate"`` (the paper's search ignores
        it).

    Returns
    -------
    Reorientation
        The identity, with a warning, when no segment is within ``cost_radius`` of the object
        in the measured pose (the caller then reports grasp ``none``) and ``touched`` is
        False, or no segment is valid.
        Invalid segments (missing keypoints) are left out of both the penetration test and the
        cost, with a warning.
    """
    if config.reorient == "estimate":
        # [ours] Estimate the tracker's error instead of searching (grasptrace.correction).
        return estimate_correction(
            segments, pivot_W, object_points_W, config=config.correction,
            weights=config.weight_array, touched=touched, hold=hold, after=after,
        )  # fmt: skip
    prob = _Problem(segments, pivot_W, object_points_W, config)
    d0, arg0, S, warnings, stop = _prologue(prob, touched)
    if stop:
        return _identity_result(prob, d0, warnings)
    res = _search(prob, d0, arg0, S, warnings, config.max_penetration, squeeze=True)
    if res is None:
        # [ours] No rotation up to squeeze_angle_deg meets the bound: raise it to the least
        # penetration among them (plus the margin) and search again.
        least = _least_small_penetration(prob)
        bound = _squeeze_bound(least, config, warnings)
        res = _search(prob, d0, arg0, S, warnings, bound, squeeze=False)
    return res


def _search(
    prob: _Problem,
    d0: np.ndarray,
    arg0: np.ndarray,
    S: np.ndarray,
    warnings: list[str],
    max_pen: float,
    squeeze: bool,
) -> Reorientation | None:
    """The direct search with penetration bound ``max_pen``; None when ``squeeze`` and no
    candidate up to ``squeeze_angle_deg`` is feasible (the caller raises the bound)."""
    config = prob.config
    cands, N, valid = prob.cands, prob.N, prob.valid
    n_axes, n_steps = len(cands.axes), cands.n_steps

    # Per candidate and segment: the least distance where known (dval, exact), else a lower
    # bound (lbound) and an upper bound (ubound: one object point's exact distance);
    # penetration certificates where the candidate was proved infeasible.
    dval = np.full((N, 16), np.inf)
    exact = np.zeros((N, 16), bool)
    lbound = np.full((N, 16), -np.inf)
    ubound = np.full((N, 16), np.inf)
    proved = np.zeros(N, bool)
    pen_lb = np.zeros(N)
    pen_known = np.zeros(N, bool)  # pen_lb is the exact penetration
    proved[0], pen_lb[0], pen_known[0] = _pen(d0) > max_pen, _pen(d0), True
    dval[0], exact[0], lbound[0], ubound[0] = d0, valid, d0, d0

    # Each segment must be certified above the feasibility threshold; cost segments above
    # _COST_BAND too (known exactly below it), which gives the cost bounds a start.
    threshold = -max_pen + _SLACK
    need_at = np.where(S, max(_COST_BAND, threshold), threshold)
    band_at = need_at + np.where(S, _COST_HEADROOM, _FEAS_HEADROOM)

    # Chain state of each axis: the last lower bound of each segment and the step it holds at;
    # the seed point of each segment (its nearest point when last evaluated).
    ref_lb = np.repeat(d0[None], n_axes, axis=0)
    ref_k = np.zeros((n_axes, 16))
    seed = np.repeat(arg0[None], n_axes, axis=0)
    seed_at = np.repeat(arg0[None], N, axis=0)  # the seed point of each pair's step
    axis_base = 1 + np.arange(n_axes) * n_steps
    pools = _Pools(n_axes * 16)
    for k in range(1, n_steps + 1):
        J = axis_base + (k - 1)
        # Lipschitz bound: a rotation by n more steps moves segment s by at most
        # 2 sin(n step / 2) perp[axis, s], and its least distance by no more.
        lb = ref_lb - 2.0 * np.sin(0.5 * (k - ref_k) * cands.step) * prob.perp - _SLACK
        lb_k = np.where(valid[None, :], lb, np.inf)
        # Upper bounds from the seed points (and infeasibility certificates), for the
        # segments to be decided; the others' are made when needed (from seed_at).
        seed_at[J] = seed
        rows, cols = np.nonzero(valid[None, :] & (lb < need_at[None, :]))
        dc = np.full((n_axes, 16), np.inf)
        dc[rows, cols] = prob.pair_distances(J[rows], cols, seed[rows, cols])
        ubound[J] = dc
        least = np.min(dc, axis=1)
        bad = least < -max_pen
        proved[J[bad]] = True
        pen_lb[J[bad]] = -least[bad]
        keep = ~bad[rows]  # a proved candidate's other segments need no decision
        r, s = rows[keep], cols[keep]
        if r.size:
            u = dc[r, s]
            # Far pairs: the distance of the object point nearest the centre may bound them
            # (their upper bounds stay the seeds': the branch and bound tightens those it needs).
            far = np.flatnonzero(u - prob.rho[s] > need_at[s])
            if far.size:
                rf, sf = r[far], s[far]
                lbc = prob.centre_lower(J[rf], sf)
                ok = lbc >= need_at[sf]
                ref_lb[rf[ok], sf[ok]], ref_k[rf[ok], sf[ok]] = lbc[ok], k
                lb_k[rf[ok], sf[ok]] = lbc[ok]
                keep = np.ones(r.size, bool)
                keep[far[ok]] = False
                r, s, u = r[keep], s[keep], u[keep]
            # Evaluate on the chain's pool where it still holds every point that can be within
            # b of the segment; re-query the others, with a margin for the next steps.
            b = np.minimum(u, band_at[s])
            ids = r * 16 + s
            move = 2.0 * np.sin(0.5 * (k - pools.k[ids]) * cands.step) * prob.perp[r, s]
            cover = pools.band[ids] - move
            nq = np.flatnonzero(~(cover >= b))
            if nq.size:
                rq, sq = r[nq], s[nq]
                margin = 2.0 * np.sin(0.5 * _POOL_STEPS * cands.step) * prob.perp[rq, sq]
                band_q = b[nq] + margin
                idx, lens = prob.ball_points(J[rq], sq, band_q)
                pools.store(ids[nq], idx, lens, k, band_q)
                cover[nq] = band_q
            idx, lens = pools.gather(ids)
            v, arg = prob.list_eval(J[r], s, idx, lens)
            hit = v <= cover
            rh, sh, vh = r[hit], s[hit], v[hit]
            dval[J[rh], sh], exact[J[rh], sh] = vh, True
            ubound[J[r], s] = np.minimum(u, v)
            lbv = np.minimum(v, cover)
            lb_k[r, s] = ref_lb[r, s] = lbv
            ref_k[r, s] = k
            found = arg >= 0
            seed[r[found], s[found]] = arg[found]
            deep = hit & (v < -max_pen)
            if np.any(deep):
                # Found by evaluation: every other segment is certified shallower than
                # max_pen, so this penetration is the candidate's exact one.
                depth = np.zeros(n_axes)
                np.maximum.at(depth, r[deep], -v[deep])
                got = depth > 0
                proved[J[got]] = True
                pen_lb[J[got]] = depth[got]
                pen_known[J[got]] = True
        lbound[J] = lb_k

    feasible = ~proved
    if squeeze and config.squeeze_angle_deg > 0:
        if not feasible[_small(cands.angle, config)].any():
            return None
    n_feasible = int(feasible.sum())
    angle = cands.angle
    n_eval = 0
    tier = np.zeros((N, 16), np.int8)  # cost bounds tried: 0 none, 1 centre, 2 pieces

    def complete(rows_: np.ndarray, mask: np.ndarray) -> None:
        """Make the distances of candidates ``rows_`` on segments ``mask`` exact."""
        r, s = np.nonzero((~exact[rows_]) & mask[None, :])
        Jr = rows_[r]
        missing = ~np.isfinite(ubound[Jr, s])
        if missing.any():
            Jm, sm = Jr[missing], s[missing]
            ubound[Jm, sm] = prob.pair_distances(Jm, sm, seed_at[Jm, sm])
        dval[Jr, s], _ = prob.exact_eval(Jr, s, ubound[Jr, s])
        exact[Jr, s] = True
        ubound[Jr, s] = dval[Jr, s]

    if n_feasible:
        # Per candidate: cost lower and upper bounds, whether its cost is exact, and the exact
        # cost (inf until then); kept up to date for the rows that change.
        lb_cost = np.full(N, np.inf)
        ub_cost = np.full(N, np.inf)
        exact_cost = np.zeros(N, bool)
        cost_known = np.full(N, np.inf)

        def update(rows_: np.ndarray) -> None:
            e = exact[rows_]
            lb_cost[rows_] = _cost(np.where(e, dval[rows_], lbound[rows_]), S, prob.w) - _SLACK
            ub_cost[rows_] = _cost(np.where(e, dval[rows_], ubound[rows_]), S, prob.w)
            exact_cost[rows_] = np.all(e | ~S[None, :], axis=1)
            cost_known[rows_] = np.where(exact_cost[rows_], ub_cost[rows_], np.inf)

        rows_f = np.flatnonzero(feasible)
        r, s = np.nonzero(~np.isfinite(ubound[rows_f]) & S[None, :])
        Jr = rows_f[r]
        ubound[Jr, s] = prob.pair_distances(Jr, s, seed_at[Jr, s])
        update(rows_f)
        while True:
            # Both bound the least cost from above (ub_cost is a cost where it is exact).
            bound = float(np.min(ub_cost))
            need = np.flatnonzero(~exact_cost & (lb_cost <= bound))  # infeasible: inf > bound
            if need.size == 0:
                break
            # Cheap bounds first, for every pair that could still matter: the nearest point of
            # the segment's centre, then of each of its pieces; then exact, the most promising
            # candidates first (a good exact cost early prunes the rest).
            r, s = np.nonzero(~exact[need] & S[None, :])
            Jr = need[r]
            level = tier[Jr, s]
            low = level.min()
            if low < 2:
                pick = level == low
                Jp, sp = Jr[pick], s[pick]
                lb_t, up_t = (prob.centre_bound if low == 0 else prob.piece_bound)(Jp, sp)
                lbound[Jp, sp] = np.maximum(lbound[Jp, sp], lb_t)
                ubound[Jp, sp] = np.minimum(ubound[Jp, sp], up_t)
                # A segment of one piece gains nothing from its pieces.
                tier[Jp, sp] = np.where((low == 0) & (prob.seg_pieces[sp] == 1), 2, low + 1)
                update(np.unique(Jp))
                continue
            need = need[np.argsort(ub_cost[need], kind="stable")[:_BATCH]]
            complete(need, S)
            update(need)
        cost = np.where(
            feasible & np.all(exact | ~S[None, :], axis=1), _cost(dval, S, prob.w), np.inf
        )
        j = _pick(cost, feasible, angle)
        complete(np.array([j]), valid)
        n_eval = int(exact.sum())
        return _result(
            prob, j, d_before=d0, d_after=dval[j], cost_segments=S,
            cost_before=_cost(d0, S, prob.w), cost_after=cost[j], feasible=True,
            n_feasible=n_feasible, warnings=warnings, n_evaluated=n_eval, bound=max_pen,
        )  # fmt: skip

    # Nothing feasible: the least penetration. Where a certificate proved a candidate
    # infeasible only a lower bound is known; those that could still beat (or tie) the least
    # exact penetration are evaluated.
    pen = np.where(pen_known, pen_lb, np.inf)
    while True:
        best = np.min(pen[pen_known])
        need = np.flatnonzero(~pen_known & (pen_lb <= best))
        if need.size == 0:
            break
        complete(need, valid)
        pen[need] = _pen(dval[need])
        pen_known[need] = True
    j = _pick(pen, pen_known, angle)
    complete(np.array([j]), valid)
    n_eval = int(exact.sum())
    warnings.append(_infeasible_warning(config, float(pen[j])))
    return _result(
        prob, j, d_before=d0, d_after=dval[j], cost_segments=S,
        cost_before=_cost(d0, S, prob.w), cost_after=_cost(dval[j], S, prob.w), feasible=False,
        n_feasible=0, warnings=warnings, n_evaluated=n_eval, bound=max_pen,
    )  # fmt: skip


def reorient_brute_force(
    segments,
    pivot_W: np.ndarray,
    object_points_W: np.ndarray,
    config: SearchConfig = SearchConfig(),
    touched: bool = False,
) -> Reorientation:
    """The same search as :func:`reorient`, as a plain loop over candidates and all points.

    The reference implementation: every candidate's 16 x m distances are evaluated. Slow (tens
    of times slower than :func:`reorient`); for tests and benchmarks.
    """
    prob = _Problem(segments, pivot_W, object_points_W, config)
    d0, _, S, warnings, stop = _prologue(prob, touched)
    if stop:
        return _identity_result(prob, d0, warnings)
    dmin = np.empty((prob.N, 16))
    for j in range(prob.N):
        dmin[j] = prob.candidate_distances(j).min(axis=1)
    pen = _pen(dmin)
    angle = prob.cands.angle
    bound = _squeeze_bound(float(pen[_small(angle, config)].min()), config, warnings)
    feasible = pen <= bound
    cost = _cost(dmin, S, prob.w)
    if feasible.any():
        j = _pick(cost, feasible, angle)
        return _result(
            prob, j, d_before=d0, d_after=dmin[j], cost_segments=S, cost_before=cost[0],
            cost_after=cost[j], feasible=True, n_feasible=int(feasible.sum()), warnings=warnings,
            n_evaluated=prob.N * int(prob.valid.sum()), bound=bound,
        )  # fmt: skip
    j = _pick(pen, np.ones(prob.N, bool), angle)
    warnings.append(_infeasible_warning(config, float(pen[j])))
    return _result(
        prob, j, d_before=d0, d_after=dmin[j], cost_segments=S, cost_before=cost[0],
        cost_after=cost[j], feasible=False, n_feasible=0, warnings=warnings,
        n_evaluated=prob.N * int(prob.valid.sum()), bound=bound,
    )  # fmt: skip
