"""Pass 2, ``reorient = "estimate"``: estimate the tracker's orientation error at a grasp.

The paper's direct search (:mod:`grasptrace.search`) picks, among rotations up to 60° that
remove the penetration, the one that brings the segments near the object in the measured
pose closest to it. It removes the penetration; it does not estimate the error: a digit the
error put beyond the cost radius is never pulled back, segments the error brought within it
are pulled in, and rotations of 30-40° are accepted though no tracker errs that much.

This module estimates the error instead, as the rotation ``w`` (a rotation vector about the
pivot, the tracker sensor) of least energy

``E(w) = sum_s a_s min(d_s(w)+, c)² / c²  +  sum_s (p_s(w) / tau)²  +  |w|² / sigma²``

- ``d_s(w)``: segment s's least surface distance to the object in the corrected pose, ``p_s``
  its penetration (depth of the deepest object point inside it). A held object is touched:
  segments that the correction can bring onto its surface are drawn to it, each at most
  ``a_s`` (the search's segment weights), whatever its distance: a digit held 2 cm clear
  costs the same whether it is 2 or 5 cm off, so it does not pull the hand toward it
  (the truncation ``c``, ``contact_radius``) [ours].
- the true hand does not penetrate the object: penetration costs ``(p / tau)²`` [ours:
  soft, not a hard bound, because the glove's per-joint errors close the measured fingers a
  few millimetres into the object, which no rotation of the whole hand undoes].
- a magnetic tracker errs by degrees, not tens of degrees: a Gaussian prior of ``sigma`` per
  axis [ours: the paper reports errors of 3-12° at grasps; the prior also fixes the rotations
  the contacts do not determine (sliding along a cylinder) at the least correction].

Unlike the search, the segments that count are decided in the corrected pose, not the
measured one. Optionally the hold's other finger configurations enter too (the mean of the
frames' contact and penetration terms): the tracker's error is held from grasp to release
and the object is rigid in the hand, so one correction must fit every frame of the hold. The
object's pose over the hold is Pass 3's, derived from the corrected hand, so in the hand's
frame it is the grasp frame's: the other frames add only their fingers (and their own glove
noise), not a new view of the error.

With the object's pose after the task refined by 3DTM (:class:`AfterEvidence`), one more
term. It assumes the tracker's error is the same rotation in the tracker's frame at the grasp
and at the release: true where the field's distortion at the place is the grasp's (the same
table, the same metal near the sensor), the rule of both of the project's simulated error
models; not true where the metal moves with the sensor (the grasped object's own: the error
then turns with the hand and the measured motion is the true one, the "penetrating-hand"
simulator model, which BENCHMARKS.md measures). The correction applied about the sensor at
both ends predicts where the hand put the object; 3DTM saw where it is. The object's
point-to-plane displacement between the two (a displacement along the surface, a symmetric
object's spin, costs nothing to first order) enters robustly as ``lambda log(1 + rms² / s²)``
[ours]. It sees the error's components across the hand's turn during the hold and along the
sensor's path, which one frame's contacts do not fix (a hand that slides around a cylinder
stays on it).

The energy is minimized over a cubic grid of rotation vectors within ``max_deg`` (step
``coarse_step_deg``), then refined around the best ``n_refine`` grid points on finer grids
down to ``fine_step_deg``. Distances use the same exact kernels as the search
(:mod:`grasptrace.proximity`), on the object points that can come within reach of each
segment (a k-d tree query with the largest motion of the segment over the grid).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from grasptrace import hand
from grasptrace.errors import ConfigError
from grasptrace.proximity import one_frame_inputs, point_segment_closest
from grasptrace.reorientation import Reorientation
from grasptrace.transforms import check_transform, invert_transform, make_transform

__all__ = [
    "AfterEvidence",
    "CorrectionConfig",
    "after_explained",
    "estimate_correction",
    "rotation_grid",
]


@dataclass(frozen=True)
class CorrectionConfig:
    """Parameters of the tracker-error estimate (all [ours]).

    Defaults tuned on the leaf suite of seeds 2800000+ (66 grasps, paper's tracker error 3-12°
    with a penetrating axis, glove noise 1-3°; ``tools/tuning/tune_reorient.py``): prior 6°, radius
    1 cm, tau 1 mm gave 80.3 % leaf; tau 2 mm 83.3 %; tau 2 mm with prior 5° and radius 7 mm
    84.8 % (the paper's search 83.3 %), the corrected hand closer to the truth in 86 % of the
    grasps (search 53 %). Priors 4-9°, radii 7-15 mm and tau 0.5-3 mm all gave 79-85 %.
    The prior was widened from 5° to 7° on the development suites 9100000+, 9200000+,
    9400000+ (penetrating) and 9300000+ (metal) (``tools/tuning/oracle_reorient.py``,
    BENCHMARKS.md, issue 16, tenth session): at 5° the estimate stopped short of the true
    correction in 68 of 70 grasps of 9400000+ and 62 of 68 of 9200000+ (median 0.65 and 0.60
    of its length), and the energy at the truth was higher than at the estimate mostly by
    the prior's term.

    Attributes
    ----------
    prior_deg : float
        Width of the Gaussian prior on the tracker's orientation error per axis, degrees
        [ours: the paper's 3-12°, whose spread per axis is about 4.6°. The prior is wider than
        that because the contact term is not a calibrated likelihood (each segment's cost is
        truncated, and the glove's calibration errors of about 1° per joint move the contacts
        by millimetres): with the spread itself as the prior, the least energy lies well
        short of the true correction. At 7° it stops at a median 0.70 and 0.72 of the true
        correction's length on the two suites].
    max_deg : float
        Largest correction considered, degrees.
    contact_radius : float
        Truncation ``c`` of the contact term, m: a segment farther than this from the object
        costs the same at any distance [ours: 7 mm; a touching digit is a few millimetres from
        the surface once the error is undone, while digits held clear stand 1-2 cm off; at
        the 1 cm contact tolerance those were pulled in].
    penetration_scale : float
        ``tau``, m: a segment ``tau`` deep in the object costs as much as one segment held
        ``c`` off [ours: 2 mm, the depth to which a glove's per-joint errors close measured
        fingers into an object they hold].
    coarse_step_deg, fine_step_deg : float
        Grid steps of the first and of the last stage, degrees.
    n_refine : int
        Grid points refined after the coarse stage (distinct local minima are kept apart).
    max_penetration : float
        A correction whose penetration is at most this (m) is reported feasible.
    after_weight : float
        ``lambda`` of the after-pose term (0 ignores the pose after the task) [ours].
    after_scale : float
        ``s``, m: the RMS point-to-plane displacement between the predicted and the refined
        pose after the task that costs ``lambda log 2``, and the most the best correction may
        leave for the pose to be used at all [ours: the tracker's position noise, 0.5-2 mm
        per sample, averaged over the frames that make the prediction, and 3DTM's].
    """

    prior_deg: float = 7.0
    max_deg: float = 15.0
    contact_radius: float = 0.007
    penetration_scale: float = 0.002
    coarse_step_deg: float = 2.5
    fine_step_deg: float = 0.4
    n_refine: int = 3
    max_penetration: float = 0.001
    after_weight: float = 4.0
    after_scale: float = 0.002

    def __post_init__(self) -> None:
        for name in ("prior_deg", "max_deg", "contact_radius", "penetration_scale",
                     "coarse_step_deg", "fine_step_deg"):  # fmt: skip
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"CorrectionConfig.{name} must be positive, found {value!r}")
        if self.fine_step_deg > self.coarse_step_deg:
            raise ConfigError(
                "CorrectionConfig.fine_step_deg must not exceed coarse_step_deg, found "
                f"{self.fine_step_deg!r} > {self.coarse_step_deg!r}"
            )
        if not (np.isfinite(self.after_weight) and self.after_weight >= 0):
            raise ConfigError(
                f"CorrectionConfig.after_weight must be >= 0, found {self.after_weight!r}"
            )
        if not (np.isfinite(self.after_scale) and self.after_scale > 0):
            raise ConfigError(
                f"CorrectionConfig.after_scale must be positive, found {self.after_scale!r}"
            )
        if int(self.n_refine) < 1:
            raise ConfigError(f"CorrectionConfig.n_refine must be >= 1, found {self.n_refine!r}")
        if not (np.isfinite(self.max_penetration) and self.max_penetration >= 0):
            raise ConfigError(
                f"CorrectionConfig.max_penetration must be >= 0 m, found {self.max_penetration!r}"
            )


@dataclass(frozen=True)
class AfterEvidence:
    """The object's pose after the task as evidence on the tracker's error at the grasp.

    Attributes
    ----------
    T_W_O_grasp : (4, 4) float
        The object's pose when it was grasped (localized before the task).
    T_W_O_moved : (4, 4) float
        Where the measured sensor's motion from the grasp frame to the release frame puts it,
        no correction applied (:func:`grasptrace.grasp.after_evidence`).
    pivot_release_W : (3,) float
        The tracker sensor's position at the release frame, m.
    T_W_O_after : (4, 4) float
        The pose 3DTM found in the 'after' image.
    points_O, normals_O : (m, 3) float
        The object's surface points (m) and unit outward normals in its own frame.
    start_W : (3,) float or None
        The correction found without this evidence (rotation vector in W, rad), if any: the
        estimate then refines around it and around the correction that best explains the
        pose after, instead of searching the whole ``max_deg`` ball again (half the cost).
    """

    T_W_O_grasp: np.ndarray
    T_W_O_moved: np.ndarray
    pivot_release_W: np.ndarray
    T_W_O_after: np.ndarray
    points_O: np.ndarray
    normals_O: np.ndarray
    start_W: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("T_W_O_grasp", "T_W_O_moved", "T_W_O_after"):
            T = check_transform(getattr(self, name), name=f"AfterEvidence.{name}")
            object.__setattr__(self, name, T)
        p = np.asarray(self.pivot_release_W, dtype=float)
        P = np.asarray(self.points_O, dtype=float)
        N = np.asarray(self.normals_O, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ConfigError(
                f"AfterEvidence.pivot_release_W: expected 3 finite values, found {p!r}"
            )
        if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or P.shape != N.shape:
            raise ConfigError(
                "AfterEvidence: expected points_O and normals_O of one shape (m, 3), m >= 1, "
                f"found {P.shape} and {N.shape}"
            )
        if not (np.isfinite(P).all() and np.isfinite(N).all()):
            raise ConfigError("AfterEvidence: points_O and normals_O must be finite")
        arrays = [("pivot_release_W", p), ("points_O", P), ("normals_O", N)]
        if self.start_W is not None:
            w0 = np.asarray(self.start_W, dtype=float)
            if w0.shape != (3,) or not np.isfinite(w0).all():
                raise ConfigError(
                    f"AfterEvidence.start_W: expected 3 finite values, found {self.start_W!r}"
                )
            arrays.append(("start_W", w0))
        for name, v in arrays:
            v = v.copy()
            v.flags.writeable = False
            object.__setattr__(self, name, v)

    def rms(self, W: np.ndarray, pivot_W: np.ndarray) -> np.ndarray:
        """(k,) RMS point-to-plane displacement (m) between the pose after the task that the
        corrections W predict and the refined one.

        Parameters
        ----------
        W : (k, 3) float
            Corrections as rotation vectors in W about the sensor, rad: at the grasp about
            ``pivot_W``, at the release about ``pivot_release_W``.
        pivot_W : (3,) float
            The sensor at the grasp frame, m.
        """
        C = Rotation.from_rotvec(W).as_matrix()  # (k, 3, 3)
        Ct = np.transpose(C, (0, 2, 1))
        A = self.T_W_O_moved @ invert_transform(self.T_W_O_grasp)  # the measured motion
        R_A, t_A = A[:3, :3], A[:3, 3]
        R_g, t_g = self.T_W_O_grasp[:3, :3], self.T_W_O_grasp[:3, 3]
        pk, pr = np.asarray(pivot_W, dtype=float), self.pivot_release_W
        # Pred = L_r A L_k⁻¹ T_W_O_grasp with L_t = [C, p_t - C p_t] (the correction about
        # the sensor at frame t): the corrected hand at both ends carries the object.
        x = Ct @ (t_g - pk) + pk  # L_k⁻¹ applied to the object's origin, (k, 3)
        x = x @ R_A.T + t_A
        t_pred = np.einsum("kij,kj->ki", C, x - pr) + pr
        R_pred = C @ R_A @ Ct @ R_g
        R_af, t_af = self.T_W_O_after[:3, :3], self.T_W_O_after[:3, 3]
        R_d = R_af.T @ R_pred  # (k, 3, 3): the predicted pose in the refined one's frame
        t_d = (t_pred - t_af) @ R_af
        # r_i = N_i·(R_d P_i + t_d - P_i) = f_i·x with x = (vec R_d, t_d, 1), so the mean
        # square is the quadratic form xᵀ M x of the points' second moments (13 x 13).
        x = np.concatenate([R_d.reshape(len(W), 9), t_d, np.ones((len(W), 1))], axis=1)
        ms = np.einsum("ki,ij,kj->k", x, self._moments, x)
        return np.sqrt(np.maximum(ms, 0.0))

    @functools.cached_property
    def _moments(self) -> np.ndarray:
        """(13, 13) mean of f fᵀ, f_i = (N_i ⊗ P_i, N_i, -N_i·P_i): see :meth:`rms`."""
        P, N = self.points_O, self.normals_O
        f = np.concatenate(
            [(N[:, :, None] * P[:, None, :]).reshape(len(P), 9), N,
             -np.einsum("mi,mi->m", N, P)[:, None]],
            axis=1,
        )  # fmt: skip
        return f.T @ f / len(P)


def rotation_grid(step_deg: float, max_deg: float, *, centre=None) -> np.ndarray:
    """Rotation vectors on a cubic grid of the given step within a ball.

    Parameters
    ----------
    step_deg : float
        Grid step, degrees.
    max_deg : float
        Ball radius, degrees (about ``centre``).
    centre : (3,) float, optional
        Ball centre, rad (default 0); the grid is offset to contain it.

    Returns
    -------
    (k, 3) float
        Rotation vectors, rad; the centre first.
    """
    n = int(np.floor(max_deg / step_deg + 1e-9))
    g = np.arange(-n, n + 1) * step_deg
    W = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    W = W[np.linalg.norm(W, axis=1) <= max_deg + 1e-9]
    W = W[np.argsort(np.linalg.norm(W, axis=1), kind="stable")]
    c = np.zeros(3) if centre is None else np.asarray(centre, dtype=float)
    return np.radians(W) + c


def _bone_distances(P: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, k) distances from points P (m, 3) to the segments [A_j, B_j] (k, 3), by matrix
    products (the expansion of |p - a - t d|², exact up to rounding of ~1e-9 m here)."""
    D = B - A
    u = P @ D.T - np.einsum("ki,ki->k", A, D)  # (p - a) . d
    dd = np.einsum("ki,ki->k", D, D)
    t = u / np.where(dd > 0, dd, 1.0)
    np.clip(t, 0.0, 1.0, out=t)
    # |p - a - t d|² = |p - a|² - t (2u - t dd), built in place (the hot loop of the estimate)
    sq = P @ A.T
    sq *= -2.0
    sq += np.einsum("mi,mi->m", P, P)[:, None]
    sq += np.einsum("ki,ki->k", A, A)
    w = t * dd
    np.subtract(2.0 * u, w, out=w)
    w *= t
    sq -= w
    np.maximum(sq, 0.0, out=sq)
    return np.sqrt(sq, out=sq)


def _palm_distances(P: np.ndarray, C: np.ndarray, half_thickness: float) -> np.ndarray:
    """(m, k) surface distances from points P (m, 3) to palm slabs with corners C (k, 4, 3):
    the distance to the quadrilateral (its plane through the diagonals' normal where the
    point projects inside, else the nearest edge) minus the half thickness. Exact for a
    planar convex quadrilateral (the palm of hand-model.md is one to within a millimetre)."""
    n = np.cross(C[:, 2] - C[:, 0], C[:, 3] - C[:, 1])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    height = np.abs(P @ n.T - np.einsum("ki,ki->k", C[:, 0], n))
    inside_pos = np.ones(height.shape, dtype=bool)
    inside_neg = np.ones(height.shape, dtype=bool)
    edge = np.full(height.shape, np.inf)
    for i in range(4):  # the quadrilateral's four edges
        a, b = C[:, i], C[:, (i + 1) % 4]
        g = np.cross(n, b - a)
        side = P @ g.T - np.einsum("ki,ki->k", g, a)
        inside_pos &= side >= 0
        inside_neg &= side <= 0
        edge = np.minimum(edge, _bone_distances(P, a, b))
    return np.where(inside_pos | inside_neg, height, edge) - half_thickness


class _Geometry:
    """The hand relative to the pivot and the object points each segment can reach."""

    def __init__(self, segments, pivot_W, object_points_W) -> None:
        a, b, radius, palm, valid, pivot, X = one_frame_inputs(
            segments, pivot_W, object_points_W, who="estimate_correction"
        )
        self.pivot = pivot
        self.X = X - pivot
        self.valid = valid[0]
        self.radius = radius
        self.h = float(segments.palm_half_thickness)
        self.a = np.where(self.valid[1:, None], a[0], pivot) - pivot  # (15, 3)
        self.b = np.where(self.valid[1:, None], b[0], pivot) - pivot
        self.palm = (palm[0] if self.valid[0] else np.broadcast_to(pivot, (4, 3))) - pivot
        self.tree = cKDTree(self.X)
        # Per segment: centre, half extent (its points lie within it of the centre), and the
        # largest distance of its vertices from the pivot (a rotation by t moves every point
        # of the segment by at most 2 sin(t / 2) times it).
        centre = np.concatenate([[self.palm.mean(axis=0)], 0.5 * (self.a + self.b)])
        half = np.concatenate(
            [
                [np.max(np.linalg.norm(self.palm - self.palm.mean(axis=0), axis=1))],
                0.5 * np.linalg.norm(self.b - self.a, axis=1),
            ]  # fmt: skip
        )
        reach = np.concatenate(
            [[np.max(np.linalg.norm(self.palm, axis=1))],
             np.maximum(np.linalg.norm(self.a, axis=1), np.linalg.norm(self.b, axis=1))]
        )  # fmt: skip
        self.centre, self.half, self.reach = centre, half, reach
        self.thick = np.concatenate([[self.h], radius])

    def pools(self, W: np.ndarray, band: float) -> list[np.ndarray]:
        """Per segment, the object points that can be its nearest, within ``band`` of its
        surface, at some rotation of ``W`` (indices into the object points).

        A rigid motion that moves every vertex of a segment (a capsule's axis, the palm's
        quadrilateral) by at most ``spread`` changes any point's distance to it by at most
        ``spread``. So about the rotations' mean, a point farther than ``band + spread`` is
        beyond ``band`` at every rotation, and one farther than the nearest point's distance
        plus ``2 spread`` is never the nearest: neither changes :meth:`distances` (speed only).
        """
        R = Rotation.from_rotvec(W).as_matrix()
        R_mid = Rotation.from_rotvec(W.mean(axis=0)).as_matrix()
        centres = np.transpose(R @ self.centre.T, (0, 2, 1))  # (k, 16, 3)
        mid = centres.mean(axis=0)
        ball = np.max(np.linalg.norm(centres - mid, axis=2), axis=0)
        r = band + self.half + self.thick + ball + 1e-9
        V = np.concatenate([self.palm, self.a, self.b]).T  # (3, 4 + 15 + 15) the vertices
        move = np.linalg.norm(R @ V - R_mid @ V, axis=1).max(axis=0)
        spread = np.concatenate([[move[:4].max()], np.maximum(move[4:19], move[19:])])
        seg = np.flatnonzero(self.valid)
        found = self.tree.query_ball_point(mid[seg], r[seg])  # one list per valid segment
        sizes = np.array([len(f) for f in found], dtype=int)
        idx = np.concatenate([np.asarray(f, dtype=int) for f in found]) if sizes.sum() else (
            np.zeros(0, int))  # fmt: skip
        owner = np.repeat(seg, sizes)  # the segment each found point belongs to
        # each point's signed distance to its segment at the mean rotation
        d = np.empty(idx.size)
        P = self.X[idx]
        palm = owner == 0
        if palm.any():
            d[palm] = _palm_distances(P[palm], (self.palm @ R_mid.T)[None], self.h)[:, 0]
        bone = ~palm
        if bone.any():
            s = owner[bone] - 1
            q = point_segment_closest(P[bone], self.a[s] @ R_mid.T, self.b[s] @ R_mid.T)
            d[bone] = np.linalg.norm(P[bone] - q, axis=1) - self.radius[s]
        nearest = np.full(16, np.inf)
        np.minimum.at(nearest, owner, d)
        limit = np.minimum(nearest + 2.0 * spread, band + spread) + 1e-9
        keep = d <= limit[owner]
        out = [np.zeros(0, int) for _ in range(16)]
        cuts = np.cumsum(sizes)[:-1]
        for s, i, k in zip(seg, np.split(idx, cuts), np.split(keep, cuts), strict=True):
            out[s] = i[k]
        return out

    def distances(self, W: np.ndarray, pools: list[np.ndarray], clip: float) -> np.ndarray:
        """(k, 16) least surface distances at the rotations ``W``, exact up to ``clip`` (m)
        and ``clip`` beyond it; +inf for invalid segments."""
        R = Rotation.from_rotvec(W).as_matrix()
        out = np.full((len(W), 16), clip)
        for s in range(16):  # 16 segments, each vectorized over rotations and points
            if not self.valid[s]:
                out[:, s] = np.inf
                continue
            idx = pools[s]
            if idx.size == 0:
                continue
            P = self.X[idx]
            if s == 0:
                d = _palm_distances(P, np.einsum("kij,cj->kci", R, self.palm), self.h)
            else:
                d = _bone_distances(P, R @ self.a[s - 1], R @ self.b[s - 1]) - self.radius[s - 1]
            out[:, s] = np.minimum(d.min(axis=0), clip)
        return out


def _frame_energy(D: np.ndarray, weights: np.ndarray, config: CorrectionConfig) -> np.ndarray:
    """(k,) contact and penetration terms of one frame for distances D (k, 16)."""
    c = config.contact_radius
    finite = np.isfinite(D)
    Df = np.where(finite, D, c)
    contact = np.sum(weights * (np.clip(Df, 0.0, c) / c) ** 2, axis=1)
    pen = np.sum((np.maximum(-Df, 0.0) / config.penetration_scale) ** 2, axis=1)
    return contact + pen


def _prior(W: np.ndarray, config: CorrectionConfig) -> np.ndarray:
    """(k,) the prior on the tracker error's size at rotation vectors W (k, 3), rad."""
    return np.sum(W * W, axis=1) / np.radians(config.prior_deg) ** 2


class _Evidence:
    """The frames of the hold the one correction must explain.

    The grasp frame and the hold's other finger configurations each give a contact and a
    penetration term; the energy takes their mean. Each frame measures the same contact
    relation (the object is rigid in the hand, the tracker's error held) with its own glove
    noise; the mean, not the sum, keeps the balance of the terms and the prior that the
    one-frame estimate was tuned with.
    """

    def __init__(self, geos, w, config: CorrectionConfig, after=None) -> None:
        self.geos = list(geos)
        self.w = w
        self.config = config
        self.after = after

    def after_term(self, W: np.ndarray) -> np.ndarray:
        """(k,) the after-pose term at the rotation vectors W (k, 3); zeros without it."""
        if self.after is None:
            return np.zeros(len(W))
        rms = self.after.rms(W, self.geos[0].pivot)
        return self.config.after_weight * np.log1p((rms / self.config.after_scale) ** 2)

    def energy(self, W: np.ndarray, reach: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(k,) energy at the rotation vectors W (k, 3); (k, 16) distances of the grasp frame,
        exact up to the contact radius or ``reach`` (m), whichever is larger."""
        clip = max(self.config.contact_radius, reach)
        E = np.zeros(len(W))
        D0 = None
        for geo in self.geos:  # the grasp frame and a few frames of the hold
            D = geo.distances(W, geo.pools(W, clip), clip)
            D0 = D if D0 is None else D0
            E = E + _frame_energy(D, self.w, self.config)
        return _prior(W, self.config) + E / len(self.geos) + self.after_term(W), D0


def _first_accepted(W: np.ndarray, D: np.ndarray, order: np.ndarray, accept, limit: int):
    """Position in ``order`` of the first rotation ``accept`` takes, asking about at most
    ``limit`` of them in batches (cheapest first); None when it takes none."""
    n = min(len(order), int(limit))
    start, batch = 0, 4
    while start < n:
        idx = order[start : min(n, start + batch)]
        ok = np.asarray(accept(W[idx], D[idx]), dtype=bool)
        if ok.any():
            return start + int(np.argmax(ok))
        start += len(idx)
        batch *= 2
    return None


def after_explained(
    after: AfterEvidence, pivot_W: np.ndarray, *, config: CorrectionConfig = CorrectionConfig()
) -> tuple[np.ndarray | None, str | None]:
    """Whether some tracker error within ``config.max_deg`` explains the pose after the task.

    [ours] The estimate uses the pose after the task only where some correction predicts it
    to within the noise scale ``after_scale``: otherwise something else moved the object (a
    pose before or after found wrong, e.g. a near-symmetric object's half-turn; the fingers
    moving the object in the hand; an error not held) and the term would mislead.

    Parameters
    ----------
    after : AfterEvidence
    pivot_W : (3,) float
        The sensor at the grasp frame (the estimate's pivot), m.
    config : CorrectionConfig
        ``max_deg``, ``after_scale``.

    Returns
    -------
    (best_W, None) or (None, warning)
        The best-fitting correction on a 1° grid (rotation vector, rad) when it explains the
        pose, else the warning the estimate gives when it drops the evidence.
    """
    pivot = np.asarray(pivot_W, dtype=float)
    # The pipeline asks before a second look and each of that look's estimates asks again:
    # the answer is kept with the evidence (it is immutable), per pivot and grid.
    cache = after.__dict__.setdefault("_explained", {})
    key = (pivot.tobytes(), config.max_deg, config.after_scale)
    if key not in cache:
        fit_grid = rotation_grid(1.0, config.max_deg)
        fit = after.rms(fit_grid, pivot)
        best = float(fit.min())
        cache[key] = (None, (
            f"no tracker error within {config.max_deg:g}° explains the pose after the task"
            f" (best {best * 1e3:.1f} mm > {config.after_scale * 1e3:g} mm): not used as"
            " evidence"
        )) if best > config.after_scale else (fit_grid[int(np.argmin(fit))], None)  # fmt: skip
        if cache[key][0] is not None:
            cache[key][0].flags.writeable = False
    return cache[key]


def estimate_correction(
    segments,
    pivot_W: np.ndarray,
    object_points_W: np.ndarray,
    *,
    config: CorrectionConfig = CorrectionConfig(),
    weights: np.ndarray | None = None,
    touched: bool = True,
    hold=None,
    after: AfterEvidence | None = None,
    accept=None,
    accept_reach: float = 0.0,
    max_accept_tests: int = 64,
):
    """Estimate the tracker's orientation error at a grasp (see the module docstring).

    Parameters
    ----------
    segments : grasptrace.hand.HandSegments
        One frame (n == 1) of the measured hand in W, metres.
    pivot_W : (3,) float
        The point the hand rotates about (tracker sensor; the wrist for keypoint input), m.
    object_points_W : (m, 3) float
        Object surface points in W, metres, m >= 1.
    config : CorrectionConfig
    weights : (16,) float, optional
        Per-segment contact weights ``a_s`` (default ``hand.SEGMENT_WEIGHTS``).
    touched : bool
        The object moved with the hand, so the hand touched it. False drops the contact term
        [ours: a hand that did not move the object may have hovered over it, and drawing its
        digits onto it made grasps of a hovering hand; only the penetration and the prior
        then decide].
    hold : grasptrace.hand.HandSegments, optional
        The hand's finger configurations at other frames of the hold (n frames), each placed
        at the grasp frame's measured hand pose (so rotating about ``pivot_W``): the object is
        rigid in the hand, so the one correction must fit them too (contact and penetration,
        the frames averaged with the grasp frame).
    after : AfterEvidence, optional
        The object's pose after the task (3DTM) and where the measured hand put it: the
        correction must also carry the object to where it was found (module docstring).
    accept : callable, optional
        ``accept(W, D) -> (k,) bool`` for rotation vectors W (k, 3) about the pivot (rad) and
        the grasp frame's segment distances there, D (k, 16), m, exact up to
        ``accept_reach``: the estimate is then the least energy among the rotations it
        accepts (tried in order of energy, at most ``max_accept_tests`` per stage), e.g.
        those whose contacts can hold a lifted object
        (:func:`grasptrace.grasp.recognize_grasp`). When it accepts none of the coarse
        stage's, the result says so in a warning and is the unconstrained one.
    accept_reach : float
        Distance up to which ``accept`` needs D exact, m (the contact tolerance).
    max_accept_tests : int
        Rotations ``accept`` is asked about per stage (the coarse grid, each finer grid).

    Returns
    -------
    grasptrace.reorientation.Reorientation
        The correction (``R`` about the pivot); ``cost_before``/``cost_after`` are the energy
        at the identity and at the estimate, ``candidate_index`` is -1 (no candidate list),
        ``cost_segments`` the segments within ``contact_radius`` after the correction,
        ``n_feasible`` the first stage's rotations within ``max_penetration`` (the whole
        grid, or near ``after.start_W`` in a second look), ``n_evaluated`` the
        rotations evaluated. The estimate is the least energy on the finest grid; it is
        reported converged (no warning) when it is not on the boundary of the ``max_deg`` ball.
    """
    from grasptrace.proximity import segment_surface_distances

    geo = _Geometry(segments, pivot_W, object_points_W)
    w = np.asarray(hand.SEGMENT_WEIGHTS if weights is None else weights, dtype=float)
    if not touched:
        w = np.zeros(16)
    hold_geos = []
    if hold is not None:
        hold_geos = [
            _Geometry(hold.frame(i), pivot_W, object_points_W)
            for i in range(hold.n)  # a few frames of the hold
            if hold.valid[i].any()
        ]
    warnings: list[str] = []
    if config.after_weight == 0:
        after = None  # the term is off: no gate, no second-look search either
    if after is not None:
        best_fit_w, why = after_explained(after, geo.pivot, config=config)
        if why is not None:
            warnings.append(why)
            after = None
    evidence = _Evidence([geo, *hold_geos], w, config, after)
    if not geo.valid.any():
        warnings.append("no hand segment has geometry; the hand was not re-oriented")
    elif not geo.valid.all():
        missing = ", ".join(n for n, v in zip(hand.SEGMENT_NAMES, geo.valid, strict=True) if not v)
        warnings.append(
            "segments without geometry (missing keypoints) were left out of the estimate: "
            + missing
        )
    n_refine = config.n_refine
    if after is not None and after.start_W is not None:
        # The second look: near the first look's estimate and the best fit of the pose after
        # (the term's minimum), at the coarse step; the identity for cost_before.
        centres = [after.start_W, best_fit_w]
        W = np.concatenate(
            [np.zeros((1, 3))]
            + [rotation_grid(config.coarse_step_deg, 1.5 * config.coarse_step_deg, centre=c)
               for c in centres]
        )  # fmt: skip
        W = W[np.linalg.norm(W, axis=1) <= np.radians(config.max_deg) + 1e-12]
        n_refine = len(centres)
    else:
        W = rotation_grid(config.coarse_step_deg, config.max_deg)
    reach = accept_reach if accept is not None else 0.0
    E, D = evidence.energy(W, reach)
    n_eval = len(W)
    n_feasible = int(np.sum(np.max(np.maximum(-np.where(np.isfinite(D), D, 0), 0), axis=1)
                            <= config.max_penetration))  # fmt: skip
    e_identity = float(E[0])
    # Refine the best grid points that are not neighbours of a better one (distinct minima).
    order = np.argsort(E, kind="stable")
    if accept is not None:
        n_test = min(len(W), int(max_accept_tests))
        ok = np.asarray(accept(W[order[:n_test]], D[order[:n_test]]), dtype=bool)
        if not ok.any():
            warnings.append(
                f"none of the {n_test} corrections of least energy was accepted (contacts that"
                " can hold the object); the unconstrained estimate is kept"
            )
            accept = None
        else:
            order = order[:n_test][ok]  # the accepted ones, least energy first
    seeds: list[np.ndarray] = []
    step = np.radians(config.coarse_step_deg)
    for i in order:
        if all(np.linalg.norm(W[i] - s) > 1.5 * step for s in seeds):
            seeds.append(W[i])
        if len(seeds) >= n_refine:
            break
    best_w, best_e = W[order[0]], float(E[order[0]])
    for s in seeds:
        centre, st = s, config.coarse_step_deg
        while st > config.fine_step_deg + 1e-9:
            st = max(st / 3.0, config.fine_step_deg)
            Wl = rotation_grid(st, 1.5 * 3.0 * st, centre=centre)
            Wl = Wl[np.linalg.norm(Wl, axis=1) <= np.radians(config.max_deg) + 1e-12]
            El, Dl = evidence.energy(Wl, reach)
            n_eval += len(Wl)
            ol = np.argsort(El, kind="stable")
            j = int(ol[0])
            if accept is not None:
                # only rotations of less energy than the accepted best can improve on it
                better = ol[El[ol] < best_e]
                f = _first_accepted(Wl, Dl, better, accept, max_accept_tests)
                if f is None:
                    continue  # none accepted is better: refine finer about the same centre
                j = int(better[f])
            centre = Wl[j]
            if El[j] < best_e:
                best_w, best_e = Wl[j], float(El[j])
    angle = float(np.linalg.norm(best_w))
    if angle > np.radians(config.max_deg) - np.radians(config.fine_step_deg):
        warnings.append(
            f"the tracker-error estimate reached the largest correction considered "
            f"({config.max_deg:g}°): the hand's error may be larger, or the contacts ambiguous"
        )
    R = Rotation.from_rotvec(best_w).as_matrix()
    T = make_transform(R, geo.pivot - R @ geo.pivot)
    X = geo.X + geo.pivot
    d_before = segment_surface_distances(segments, X)[0].min(axis=1)
    d_after = segment_surface_distances(segments.transformed(T), X)[0].min(axis=1)
    pen_b = float(max(0.0, -np.min(d_before))) if np.isfinite(d_before).any() else 0.0
    pen_a = float(max(0.0, -np.min(d_after))) if np.isfinite(d_after).any() else 0.0
    return Reorientation(
        R=R,
        axis=best_w / angle if angle > 0 else np.zeros(3),
        angle_deg=float(np.degrees(angle)),
        T_W_correction=T,
        cost_before=e_identity,
        cost_after=best_e,
        penetration_before=pen_b,
        penetration_after=pen_a,
        feasible=bool(pen_a <= config.max_penetration),
        n_feasible=n_feasible,
        warnings=tuple(warnings),
        candidate_index=-1,
        cost_segments=geo.valid & (d_after <= config.contact_radius),
        distance_before=d_before,
        distance_after=d_after,
        n_evaluated=int(n_eval),
        penetration_bound=float(config.max_penetration),
    )
