"""3DTM: object localization in range data (analysis.md §3.3).

A least-squares fit of an object's oriented surface points to range points under a Lorentzian
error ρ(z) = log(1 + z²/(2σ²)) (a Cauchy loss with scale √2·σ) [paper, lit]:

- residuals are point-to-plane, along the model's normals: ``z_i = n_i · (p_i − q_i)`` with
  ``p_i``, ``n_i`` the model point and normal moved into the world and ``q_i`` the closest
  range point, re-associated every iteration (by default "closest" also weighs the normals'
  agreement, ``RegistrationConfig.normal_weight`` [ours]);
- only model points whose normals face the camera take part;
- each iteration is one iteratively reweighted Gauss–Newton step on se(3) (6×6 normal
  equations, weights ``1 / (1 + z²/(2σ²))``);
- σ is annealed geometrically from a few centimetres to the sensor noise (coarse to fine).

:func:`localize` starts from three orthogonal poses at a gross position (each principal axis
of the object vertical in turn, resting on the table) and keeps the least RMS [paper];
:func:`localize_best` chooses among several object models [ours].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from grasptrace.elevation import ElevationMap, TablePlane, free_space_violation
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.surface import OrientedPoints, normals_from_points
from grasptrace.transforms import apply_transform, check_transform, make_transform

__all__ = [
    "RegistrationConfig",
    "RegistrationResult",
    "ModelChoice",
    "register",
    "localize",
    "localize_best",
    "initial_poses",
    "lorentzian",
]


@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of 3DTM. [paper] where the paper fixes them, else [ours].

    Attributes
    ----------
    sigma_start : float
        First Lorentzian σ, metres ("a few centimetres").
    sigma_end : float
        Last σ: the sensor noise, metres.
    n_levels : int
        Number of σ levels, geometrically spaced from ``sigma_start`` to ``sigma_end``.
    max_iterations_per_level : int
        Gauss–Newton iterations allowed at each σ level.
    step_tolerance : float
        A level has converged when the step changes the matched points' residuals by less
        than ``step_tolerance · σ`` RMS (to first order), or by less than ten times that
        for ``dither_iterations`` steps in a row: the fit dithers between neighbouring
        matches (seen on a cap seated on its jar: a 6-step cycle of 0.1 mm, 0.7° steps)
        [ours].
    dither_iterations : int
        See ``step_tolerance``.
    association_factor : float
        Range points farther than ``max(association_factor · σ, min_association_distance)``
        from a model point are not matched to it.
    min_association_distance : float
        Floor of the matching distance, metres (about the range image's point spacing).
    normal_weight : float
        Association distance² is ``|p − q|² + normal_weight² · |n_p − n_q|²`` (metres), with
        ``n_q`` the range points' PCA normals: 0 gives plain closest points (the spec); a
        few centimetres keep a model face from matching a perpendicular range face it lies
        under, which otherwise lets a box slide along its length.
    coarse_max_points : int
        Levels before the last use at most this many model points (an even subset).
    visibility_cos : float
        A model point takes part when ``n · (c − p) / |c − p|`` exceeds this (c the camera).
    score_visibility_cos : float
        The same bound for the model points a fit is scored on (inlier fraction, RMS,
        coverage) [ours: 0.25]: faces seen within about 15° of edge-on may have no returns,
        so they neither confirm nor count against a fit.
    normal_gate_cos : float
        A model point and a range point match only when their normals agree to better than
        arccos of this (the range normals by local PCA; the nearest agreeing one of the 4
        nearest) [ours: 0.5, 60°; -1 disables]. Range
        sensors lose the returns of faces seen nearly edge-on; without the gate such a face's
        model points latch onto the table or the next face and pull the fit off.
    inlier_k : float
        Inliers: matched visible points with ``|z| < inlier_k · sigma_end``.
    min_inlier_fraction : float
        A fit is accepted (``converged``) only with at least this inlier fraction.
    min_correspondences : int
        Fewer matched points than this end the fit as failed.
    max_rotation_step : float
        Largest rotation of one step, rad (keeps early steps from overshooting).
    selection : str
        How :func:`register` picks among several initial poses (accepted fits, those with at
        least ``min_inlier_fraction``, always first): ``"rms_truncated"`` (least RMS over all
        visible model points with each residual capped at ``inlier_k · sigma_end`` and
        unmatched points counted at the cap: the paper's least-RMS rule made robust),
        ``"rms"`` (least inlier RMS: a wrong pose matching a few points well can win) or
        ``"cost"`` (least mean Lorentzian cost).
    crop_margin : float
        :func:`localize` keeps range points within the model's radius plus this of the gross
        position (horizontally), metres.
    table_clearance : float
        :func:`localize` drops range points lower than this above the table plane, metres.
    align_yaw_to_scene : bool
        :func:`localize` turns each initial pose about the vertical so that the object's
        longer horizontal axis follows the longer axis of the cropped range points.
    yaw_offsets_deg : tuple of float
        Extra turns about the vertical tried for each of the three poses, degrees
        (``(0.0,)``: the paper's three poses only).
    top_height_slack : float
        When :func:`localize` is told the height of the object's top (from the elevation
        difference), only the fits whose top is within this of the best-matching one compete,
        metres [ours: a key standing in a holder is not fitted lying flat].
    top_height_tolerance : float
        ... and fits whose top misses it by more than this do not count at all, metres
        [ours: 1.5 cm]; when none is left, the resting pose whose top matches is kept.
    support_slack : float
        With the top height known, only the fits whose lowest point comes within this of the
        lowest-resting one compete too, metres [ours: a block whose width and height differ
        by 2 mm otherwise fits turned by 90° as well, floating over the table by the
        difference].
    free_space_tolerance : float
        When no model fits, a pose that puts the model's surface more than this above what
        the "before" image saw there is contradicted, metres (see
        :func:`grasptrace.elevation.free_space_violation`) [ours: 5 mm].
    """

    sigma_start: float = 0.03
    sigma_end: float = 0.0015
    n_levels: int = 6
    max_iterations_per_level: int = 20
    step_tolerance: float = 0.01
    dither_iterations: int = 8
    association_factor: float = 4.0
    min_association_distance: float = 0.005
    normal_weight: float = 0.02
    coarse_max_points: int = 1500
    visibility_cos: float = 0.05
    score_visibility_cos: float = 0.25
    normal_gate_cos: float = 0.5
    inlier_k: float = 3.0
    min_inlier_fraction: float = 0.5
    min_correspondences: int = 12
    max_rotation_step: float = 0.2
    selection: str = "rms_truncated"
    crop_margin: float = 0.03
    table_clearance: float = 0.004
    align_yaw_to_scene: bool = True
    yaw_offsets_deg: tuple[float, ...] = (0.0,)
    top_height_slack: float = 0.005
    top_height_tolerance: float = 0.015
    support_slack: float = 0.001
    free_space_tolerance: float = 0.005

    def __post_init__(self) -> None:
        positive = (
            "sigma_start",
            "sigma_end",
            "step_tolerance",
            "association_factor",
            "min_association_distance",
            "inlier_k",
            "max_rotation_step",
            "free_space_tolerance",
        )
        for name in positive:
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"RegistrationConfig.{name}: expected > 0, found {v}")
        if self.sigma_end > self.sigma_start:
            raise ConfigError(
                f"RegistrationConfig: expected sigma_end <= sigma_start, found "
                f"{self.sigma_end} > {self.sigma_start}"
            )
        for name in ("normal_weight", "top_height_slack", "support_slack",
                     "top_height_tolerance"):  # fmt: skip
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"RegistrationConfig.{name}: expected >= 0, found {v}")
        for name in ("n_levels", "max_iterations_per_level", "coarse_max_points",
                     "dither_iterations"):  # fmt: skip
            if int(getattr(self, name)) < 1:
                raise ConfigError(
                    f"RegistrationConfig.{name}: expected >= 1, found {getattr(self, name)}"
                )
        if self.min_correspondences < 6:
            raise ConfigError(
                f"RegistrationConfig.min_correspondences: expected >= 6 (six pose unknowns), "
                f"found {self.min_correspondences}"
            )
        if not 0.0 <= self.min_inlier_fraction <= 1.0:
            raise ConfigError(
                f"RegistrationConfig.min_inlier_fraction: expected in [0, 1], found "
                f"{self.min_inlier_fraction}"
            )
        if self.selection not in ("rms_truncated", "rms", "cost"):
            raise ConfigError(
                f"RegistrationConfig.selection: expected 'rms_truncated', 'rms' or 'cost', found "
                f"{self.selection!r}"
            )
        for name in ("visibility_cos", "score_visibility_cos"):
            if not -1.0 < getattr(self, name) < 1.0:
                raise ConfigError(
                    f"RegistrationConfig.{name}: expected in (-1, 1), found {getattr(self, name)}"
                )
        if not -1.0 <= self.normal_gate_cos < 1.0:
            raise ConfigError(
                f"RegistrationConfig.normal_gate_cos: expected in [-1, 1), found "
                f"{self.normal_gate_cos}"
            )
        if len(self.yaw_offsets_deg) < 1:
            raise ConfigError("RegistrationConfig.yaw_offsets_deg: expected at least one value")

    def sigmas(self) -> np.ndarray:
        """The annealing schedule, (n_levels,) metres, decreasing."""
        return np.geomspace(self.sigma_start, self.sigma_end, int(self.n_levels))


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of a 3DTM fit.

    Attributes
    ----------
    T_W_O : (4, 4) float
        Estimated pose of the object in the world.
    rms : float or None
        RMS point-to-plane residual over the inliers, metres; None without inliers.
    inlier_fraction : float
        Inliers (|z| < inlier_k · sigma_final) over the visible model points.
    iterations : int
        Gauss–Newton iterations of the chosen fit, all levels.
    converged : bool
        The last σ level met the step tolerance within its iterations, and the inlier
        fraction is at least ``min_inlier_fraction``.
    sigma_final : float
        The last σ, metres.
    cost : float
        Mean Lorentzian cost at ``sigma_final`` over the visible model points (unmatched
        points count at the matching distance).
    n_visible : int
        Model points facing the camera at the final pose.
    n_inliers : int
        Inlier count.
    initial_index : int
        Which initial pose the chosen fit started from.
    rms_truncated : float
        RMS over the visible model points of the residuals capped at ``inlier_k ·
        sigma_final`` (unmatched points count at the cap), metres.
    candidate_score : (k,) float
        The selection key (``config.selection``) of the fit from each initial pose (inf
        where undefined); the least among accepted fits was chosen.
    candidate_inlier_fraction : (k,) float
        Inlier fraction of the fit from each initial pose.
    warnings : tuple of str
    """

    T_W_O: np.ndarray
    rms: float | None
    inlier_fraction: float
    iterations: int
    converged: bool
    sigma_final: float
    cost: float
    n_visible: int
    n_inliers: int
    initial_index: int
    rms_truncated: float
    candidate_score: np.ndarray
    candidate_inlier_fraction: np.ndarray
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ModelChoice:
    """The best of several object models fitted to one gross position [ours].

    Attributes
    ----------
    name : str
        The chosen model.
    result : RegistrationResult
        Its fit.
    scores : dict of str to float
        Each model's score: the harmonic mean of its inlier fraction and the fraction of the
        cropped range points above the table that its fitted surface explains.
    results : dict of str to RegistrationResult
        Every model's fit.
    warnings : tuple of str
    """

    name: str
    result: RegistrationResult
    scores: dict[str, float]
    results: dict[str, RegistrationResult]
    warnings: tuple[str, ...] = ()


def lorentzian(z: np.ndarray, sigma: float) -> np.ndarray:
    """Lorentzian error ρ(z) = log(1 + z²/(2σ²)) of residuals z (m), elementwise."""
    z = np.asarray(z, dtype=float)
    return np.log1p(z * z / (2.0 * sigma * sigma))


# ----------------------------------------------------------------------------------------------
# Input checks


def _check_scene(scene_points_W: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    pts = np.asarray(scene_points_W, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GrasptraceError(
            f"scene_points_W: expected an (m, 3) array of range points, found {pts.shape}"
        )
    finite = np.all(np.isfinite(pts), axis=1)
    warnings: tuple[str, ...] = ()
    if not finite.all():
        warnings = (f"{int((~finite).sum())} non-finite range points were ignored",)
        pts = pts[finite]
    if pts.shape[0] == 0:
        raise GrasptraceError("scene_points_W: expected range points, found none")
    return pts, warnings


def _check_vector(v: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise GrasptraceError(f"{name}: expected a finite (3,) position in metres, found {a!r}")
    return a


# ----------------------------------------------------------------------------------------------
# The fit


@dataclass(frozen=True)
class _Fit:
    T: np.ndarray
    iterations: int
    level_converged: bool
    failed: str | None


@dataclass(frozen=True)
class _Score:
    rms: float | None
    inlier_fraction: float
    cost: float
    n_visible: int
    n_inliers: int
    rms_truncated: float


def _key(p: np.ndarray, n: np.ndarray, normal_weight: float) -> np.ndarray:
    """Association keys: positions, with the weighted normals appended when they count."""
    return p if normal_weight == 0 else np.hstack([p, normal_weight * n])


def _scene_tree(
    scene: np.ndarray, camera: np.ndarray, normal_weight: float
) -> tuple[cKDTree, np.ndarray | None]:
    """The association tree and the scene normals (None with fewer than 3 points)."""
    if scene.shape[0] < 3:
        pad = scene if normal_weight == 0 else np.hstack([scene, np.zeros_like(scene)])
        return cKDTree(pad), None
    n = normals_from_points(scene, camera, k=12)
    return cKDTree(_key(scene, n, normal_weight)), n


def _match(tree: cKDTree, snormals, p: np.ndarray, n: np.ndarray, bound: float, cfg):
    """Nearest range point of each model point within ``bound`` whose normal agrees with the
    model normal (``normal_gate_cos``, among the 4 nearest): (distance, index), inf and
    the tree size where none.

    A model face the sensor did not see (seen edge-on) must not latch onto the table or a
    neighbouring face, which have other normals.
    """
    key = _key(p, n, cfg.normal_weight)
    if snormals is None or cfg.normal_gate_cos <= -1.0:
        return tree.query(key, distance_upper_bound=bound)
    d, j = tree.query(key, k=4, distance_upper_bound=bound)
    found = np.isfinite(d)
    jj = np.where(found, j, 0)
    agree = found & (np.einsum("mi,mki->mk", n, snormals[jj]) > cfg.normal_gate_cos)
    first = np.argmax(agree, axis=1)
    rows = np.arange(len(p))
    has = agree[rows, first]
    return np.where(has, d[rows, first], np.inf), np.where(has, j[rows, first], tree.n)


def _visible(p: np.ndarray, n: np.ndarray, camera: np.ndarray, cos_min: float) -> np.ndarray:
    view = camera - p
    return np.einsum("ij,ij->i", n, view) > cos_min * np.linalg.norm(view, axis=1)


class _Occluders:
    """Range points that may hide model points from the camera (other objects).

    A model point is hidden when one of the 4 range points nearest its line of sight (within
    ``angle`` rad) is nearer the camera by more than ``depth_margin`` m.
    """

    def __init__(self, points_W: np.ndarray, camera: np.ndarray, angle: float = 0.004,
                 depth_margin: float = 0.005):  # fmt: skip
        v = points_W - camera
        self.depth = np.linalg.norm(v, axis=1)
        self.tree = cKDTree(v / self.depth[:, None])
        self.camera, self.angle, self.margin = camera, angle, depth_margin

    def hidden(self, p: np.ndarray) -> np.ndarray:
        v = p - self.camera
        dist = np.linalg.norm(v, axis=1)
        k = min(4, self.tree.n)
        d, j = self.tree.query(v / dist[:, None], k=k, distance_upper_bound=self.angle)
        d, j = d.reshape(len(p), k), j.reshape(len(p), k)
        found = np.isfinite(d)
        near = np.where(found, self.depth[np.where(found, j, 0)], np.inf)
        return np.any(near < dist[:, None] - self.margin, axis=1)


def _posed(T: np.ndarray, P: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = T[:3, :3]
    return P @ R.T + T[:3, 3], N @ R.T


def _solve_step(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Least-norm solution of H x = -g; directions H cannot see (symmetries) get no step."""
    vals, vecs = np.linalg.eigh(H)
    keep = vals > 1e-9 * max(vals[-1], 1e-300)
    coef = np.zeros(6)
    proj = vecs.T @ g
    coef[keep] = -proj[keep] / vals[keep]
    return vecs @ coef


def _fit_one(
    P: np.ndarray,
    N: np.ndarray,
    tree: cKDTree,
    snormals: np.ndarray | None,
    scene: np.ndarray,
    camera: np.ndarray,
    T0: np.ndarray,
    cfg: RegistrationConfig,
) -> _Fit:
    T = T0.copy()
    sigmas = cfg.sigmas()
    m = P.shape[0]
    stride = int(np.ceil(m / cfg.coarse_max_points))
    iterations = 0
    level_converged = False
    for level, sigma in enumerate(sigmas):
        last = level == len(sigmas) - 1
        Pl, Nl = (P, N) if last or stride == 1 else (P[::stride], N[::stride])
        bound = max(cfg.association_factor * sigma, cfg.min_association_distance)
        level_converged = False
        small_steps = 0
        for _ in range(int(cfg.max_iterations_per_level)):
            iterations += 1
            p, n = _posed(T, Pl, Nl)
            vis = _visible(p, n, camera, cfg.visibility_cos)
            p, n = p[vis], n[vis]
            d, j = _match(tree, snormals, p, n, bound, cfg)
            ok = np.isfinite(d)
            if ok.sum() < cfg.min_correspondences:
                return _Fit(
                    T,
                    iterations,
                    False,
                    f"only {int(ok.sum())} model points found a range point within "
                    f"{bound * 1000:.1f} mm at σ = {sigma * 1000:.1f} mm (expected at least "
                    f"{cfg.min_correspondences}): the object is not where the fit started",
                )
            p, n = p[ok], n[ok]
            diff = p - scene[j[ok]]
            z = np.einsum("ij,ij->i", n, diff)
            w = 1.0 / (1.0 + z * z / (2.0 * sigma * sigma))
            c = p.mean(axis=0)  # rotate about the matched points' centroid (conditioning)
            J = np.empty((p.shape[0], 6))
            J[:, :3] = np.cross(n, diff) + np.cross(p - c, n)
            J[:, 3:] = n
            Jw = J * w[:, None]
            step = _solve_step(Jw.T @ J, Jw.T @ z)
            omega, v = step[:3], step[3:]
            angle = np.linalg.norm(omega)
            if angle > cfg.max_rotation_step:
                omega = omega * (cfg.max_rotation_step / angle)
                angle = cfg.max_rotation_step
            R_d = Rotation.from_rotvec(omega).as_matrix()
            T = make_transform(R_d, c - R_d @ c + v) @ T
            # Converged when the step changes the residuals (to first order) by less than
            # step_tolerance·σ RMS: motions the data cannot see, such as turning a
            # cylinder about its axis, do not count.
            change = np.sqrt(np.mean((J @ np.concatenate([omega, v])) ** 2))
            if change < cfg.step_tolerance * sigma:
                level_converged = True
                break
            small_steps = small_steps + 1 if change < 10.0 * cfg.step_tolerance * sigma else 0
            if small_steps >= cfg.dither_iterations:
                level_converged = True
                break
    return _Fit(T, iterations, level_converged, None)


def _score(
    T: np.ndarray,
    P: np.ndarray,
    N: np.ndarray,
    tree: cKDTree,
    snormals: np.ndarray | None,
    scene: np.ndarray,
    camera: np.ndarray,
    cfg: RegistrationConfig,
    occluders: _Occluders | None = None,
) -> _Score:
    sigma = float(cfg.sigma_end)
    bound = max(cfg.association_factor * sigma, cfg.min_association_distance)
    p, n = _posed(T, P, N)
    vis = _visible(p, n, camera, cfg.score_visibility_cos)
    if occluders is not None and vis.any():
        vis[vis] = ~occluders.hidden(p[vis])
    n_vis = int(vis.sum())
    if n_vis == 0:
        return _Score(None, 0.0, float(lorentzian(bound, sigma)), 0, 0, cfg.inlier_k * sigma)
    p, n = p[vis], n[vis]
    d, j = _match(tree, snormals, p, n, bound, cfg)
    ok = np.isfinite(d)
    z = np.full(n_vis, bound)
    z[ok] = np.einsum("ij,ij->i", n[ok], p[ok] - scene[j[ok]])
    inl = ok & (np.abs(z) < cfg.inlier_k * sigma)
    n_in = int(inl.sum())
    rms = float(np.sqrt(np.mean(z[inl] ** 2))) if n_in else None
    cost = float(np.mean(lorentzian(z, sigma)))
    cap = cfg.inlier_k * sigma
    rms_t = float(np.sqrt(np.mean(np.minimum(np.abs(z), cap) ** 2)))
    return _Score(rms, n_in / n_vis, cost, n_vis, n_in, rms_t)


def _model_radius(model: OrientedPoints) -> float:
    c = model.points.mean(axis=0)
    return float(np.linalg.norm(model.points - c, axis=1).max())


def register(
    model: OrientedPoints,
    scene_points_W: np.ndarray,
    T_W_O_init: np.ndarray,
    camera_center_W: np.ndarray,
    config: RegistrationConfig | None = None,
    occluders_W: np.ndarray | None = None,
) -> RegistrationResult:
    """Fit an object model to range points from one or several initial poses (3DTM).

    Parameters
    ----------
    model : OrientedPoints
        The object's oriented surface points, object frame, metres.
    scene_points_W : (s, 3) float
        Range points, world frame, metres (non-finite rows are ignored with a warning). Crop
        them to the object's neighbourhood first for speed (:func:`localize` does).
    T_W_O_init : (4, 4) or (k, 4, 4) float
        Initial object pose(s) in the world.
    camera_center_W : (3,) float
        Position of the range sensor in the world (for visibility), metres.
    config : RegistrationConfig, optional
    occluders_W : (o, 3) float, optional
        Range points of other objects that may hide parts of the model (a holder the object
        stands in): hidden model points neither confirm nor count against a fit's score.

    Returns
    -------
    RegistrationResult
        With several initial poses, the fit chosen by ``config.selection``.
    """
    cfg = config or RegistrationConfig()
    if not isinstance(model, OrientedPoints):
        raise GrasptraceError(f"model: expected OrientedPoints, found {type(model).__name__}")
    starts = _fit_starts(model, scene_points_W, T_W_O_init, camera_center_W, cfg, occluders_W)
    # Accepted fits first; among the rest the same key decides.
    best = int(np.lexsort((starts.key, ~starts.accepted))[0])
    return _result(starts, best, cfg)


@dataclass(frozen=True)
class _Starts:
    """The fits from every start, their scores, selection keys and acceptance."""

    fits: list
    scores: list
    key: np.ndarray
    frac: np.ndarray
    accepted: np.ndarray
    warnings: tuple[str, ...]
    score_at: object = None  # T_W_O (4, 4) -> the score of the model posed there


def _fit_starts(
    model: OrientedPoints,
    scene_points_W: np.ndarray,
    T_W_O_init: np.ndarray,
    camera_center_W: np.ndarray,
    cfg: RegistrationConfig,
    occluders_W: np.ndarray | None,
) -> _Starts:
    """3DTM from each start on one scene (trees and normals built once), scored."""
    scene, warnings = _check_scene(scene_points_W)
    camera = _check_vector(camera_center_W, "camera_center_W")
    inits = check_transform(T_W_O_init, name="T_W_O_init", batch=True, atol=1e-6)
    occ = None
    if occluders_W is not None:
        o = np.asarray(occluders_W, dtype=float)
        if o.ndim != 2 or o.shape[1] != 3:
            raise GrasptraceError(f"occluders_W: expected an (m, 3) array, found {o.shape}")
        o = o[np.all(np.isfinite(o), axis=1)]
        occ = _Occluders(o, camera) if len(o) else None
    # Range points beyond the model's reach from every start (radius plus the widest
    # matching distance) can never be matched: drop them before building the trees.
    P, N = model.points, model.normals
    reach = _model_radius(model) + max(
        cfg.association_factor * cfg.sigma_start, cfg.min_association_distance
    )
    starts = inits[:, :3, :3] @ P.mean(axis=0) + inits[:, :3, 3]  # (k, 3) model centroids
    d2 = ((scene[:, None, :] - starts[None]) ** 2).sum(axis=2).min(axis=1)
    scene = scene[d2 <= reach * reach]  # may be empty: the fits then fail and say so
    tree, snormals = _scene_tree(scene, camera, cfg.normal_weight)
    fits = [_fit_one(P, N, tree, snormals, scene, camera, T0, cfg) for T0 in inits]
    scores = [_score(f.T, P, N, tree, snormals, scene, camera, cfg, occ) for f in fits]
    rms = np.array([np.inf if s.rms is None else s.rms for s in scores])
    frac = np.array([s.inlier_fraction for s in scores])
    cost = np.array([s.cost for s in scores])
    accepted = (frac >= cfg.min_inlier_fraction) & np.array([f.failed is None for f in fits])

    if cfg.selection == "rms":
        key = np.where(accepted, rms, np.inf)
    elif cfg.selection == "cost":
        key = cost
    else:
        key = np.array([s.rms_truncated for s in scores])

    def score_at(T: np.ndarray):
        return _score(T, P, N, tree, snormals, scene, camera, cfg, occ)

    return _Starts(fits, scores, key, frac, accepted, warnings, score_at)


def _result(starts: _Starts, best: int, cfg: RegistrationConfig) -> RegistrationResult:
    """The RegistrationResult of start ``best``, with its notes."""
    fit, sc = starts.fits[best], starts.scores[best]
    notes = list(starts.warnings)
    if fit.failed is not None:
        notes.append(f"3DTM failed: {fit.failed}")
    elif not fit.level_converged:
        notes.append(
            f"3DTM did not converge: the last σ level ({cfg.sigma_end * 1000:.1f} mm) still "
            f"moved the model after {cfg.max_iterations_per_level} iterations"
        )
    if sc.inlier_fraction < cfg.min_inlier_fraction:
        notes.append(
            f"3DTM fit rejected: inlier fraction {sc.inlier_fraction:.2f} is below "
            f"{cfg.min_inlier_fraction:.2f} (the model does not match the range data there)"
        )
    if sc.rms is None:
        notes.append("3DTM: no inliers, so no RMS error")
    converged = (
        fit.failed is None and fit.level_converged and sc.inlier_fraction >= cfg.min_inlier_fraction
    )
    return RegistrationResult(
        T_W_O=fit.T,
        rms=sc.rms,
        inlier_fraction=sc.inlier_fraction,
        iterations=fit.iterations,
        converged=bool(converged),
        sigma_final=float(cfg.sigma_end),
        cost=sc.cost,
        n_visible=sc.n_visible,
        n_inliers=sc.n_inliers,
        initial_index=best,
        rms_truncated=sc.rms_truncated,
        candidate_score=starts.key,
        candidate_inlier_fraction=starts.frac,
        warnings=tuple(notes),
    )


# ----------------------------------------------------------------------------------------------
# Initial poses and localization


def _principal_axes(points: np.ndarray) -> np.ndarray:
    """Principal axes (3, 3), columns by decreasing variance, right-handed."""
    c = points - points.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    axes = vecs[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return axes


def _resting_axes(model: OrientedPoints, min_face_fraction: float = 0.05) -> np.ndarray:
    """Axes (3, 3) to stand the object on, columns by decreasing variance, right-handed.

    The principal axes, except that the normals of large flat faces (a cluster of equal
    normals holding at least ``min_face_fraction`` of the points) take precedence: a
    square-section stick's principal axes across it are arbitrary (any direction in the
    section has the same variance), so resting it on them would stand it on an edge.
    """
    pts, nrm = model.points, model.normals
    pca = _principal_axes(pts)
    # Face axes: unique normal directions (sign ignored), largest clusters first.
    flipped = np.where((nrm @ np.array([0.57, 0.59, 0.571]))[:, None] < 0, -nrm, nrm)
    keys, counts = np.unique(np.round(flipped, 2), axis=0, return_counts=True)
    faces = []
    for j in np.argsort(-counts):
        if counts[j] < min_face_fraction * len(pts) or len(faces) == 2:
            break
        f = keys[j] / np.linalg.norm(keys[j])
        if all(abs(f @ g) < 0.1 for g in faces):  # only (nearly) orthogonal face axes
            faces.append(f)
    if not faces:
        return pca
    a = faces[0]
    if len(faces) == 2:
        b = faces[1] - (faces[1] @ a) * a
    else:  # the principal axis of the points across the face axis
        c = pts - pts.mean(axis=0)
        c = c - np.outer(c @ a, a)
        _, vecs = np.linalg.eigh(c.T @ c)
        b = vecs[:, -1] - (vecs[:, -1] @ a) * a
    b /= np.linalg.norm(b)
    basis = np.stack([a, b, np.cross(a, b)], axis=1)
    var = ((pts - pts.mean(axis=0)) @ basis).var(axis=0)
    axes = basis[:, np.argsort(-var, kind="stable")]
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return axes


def _support(
    gross_position_W: np.ndarray, table_plane: TablePlane | None
) -> tuple[np.ndarray, float]:
    """Up direction and support height (``up · p`` of the surface the object rests on)."""
    if table_plane is None:
        up = np.array([0.0, 0.0, 1.0])
        return up, float(gross_position_W[2])
    return np.asarray(table_plane.normal, dtype=float), float(table_plane.offset)


def initial_poses(
    model: OrientedPoints,
    gross_position_W: np.ndarray,
    table_plane: TablePlane | None = None,
    heading_W: np.ndarray | None = None,
    yaw_offsets_deg: tuple[float, ...] = (0.0,),
) -> np.ndarray:
    """Three orthogonal initial poses resting on the table at the gross position [paper].

    Pose i stands the object on its i-th principal axis (largest variance first; the normals
    of large flat faces take precedence over principal axes [ours], so that a square stick
    lies on a face, not on an edge): that axis is vertical, the longer of the other two
    follows ``heading_W``, and the lowest model point touches the support surface, with the
    model's centroid above the gross position.

    Parameters
    ----------
    model : OrientedPoints
    gross_position_W : (3,) float
        Gross position on the table, world frame, metres.
    table_plane : TablePlane, optional
        The support surface; default the horizontal plane through ``gross_position_W``.
    heading_W : (3,) float, optional
        Horizontal direction for the object's longer horizontal axis; default world x.
    yaw_offsets_deg : tuple of float
        Turns about the vertical applied to each of the three poses, degrees.

    Returns
    -------
    (3 · len(yaw_offsets_deg), 4, 4) float
        Poses ``T_W_O``, grouped by axis.
    """
    g = _check_vector(gross_position_W, "gross_position_W")
    up, height = _support(g, table_plane)
    h = np.array([1.0, 0.0, 0.0]) if heading_W is None else np.asarray(heading_W, dtype=float)
    h = h - (h @ up) * up
    if np.linalg.norm(h) < 1e-9:
        h = np.array([0.0, 1.0, 0.0]) - up[1] * up
    h /= np.linalg.norm(h)
    axes = _resting_axes(model)
    centroid = model.points.mean(axis=0)
    poses = []
    for i in range(3):
        a = axes[:, i]  # vertical
        b = axes[:, 0] if i != 0 else axes[:, 1]  # longer horizontal axis
        B_O = np.stack([b, np.cross(a, b), a], axis=1)
        for yaw in yaw_offsets_deg:
            hy = Rotation.from_rotvec(np.radians(yaw) * up).apply(h)
            B_W = np.stack([hy, np.cross(up, hy), up], axis=1)
            R = B_W @ B_O.T
            Rc = R @ centroid
            lowest = float((model.points @ R.T @ up).min())
            t = (g - (g @ up) * up) - (Rc - (Rc @ up) * up) + (height - lowest) * up
            poses.append(make_transform(R, t))
    return np.stack(poses)


def _crop(
    scene: np.ndarray,
    centre: np.ndarray,
    up: np.ndarray,
    radius: float,
    margin: float,
    table_plane: TablePlane | None,
    clearance: float,
    top: float | None = None,
) -> np.ndarray:
    """Range points in an upright cylinder about ``centre`` (on the support surface).

    Horizontal distance at most ``radius + margin``; height above the support at most
    ``2·radius + margin`` (the object stands on the table in any orientation), or ``top +
    margin`` when higher (it may stand on another object), and, with a table plane, at least
    ``clearance`` (the table itself is dropped).
    """
    rel = scene - centre
    h = rel @ up
    horiz = rel - np.outer(h, up)
    near = np.einsum("ij,ij->i", horiz, horiz) <= (radius + margin) ** 2
    near &= h <= max(2.0 * radius, top if top is not None else 0.0) + margin
    near &= h >= (clearance if table_plane is not None else -margin)
    return scene[near]


def _heading(points: np.ndarray, up: np.ndarray) -> np.ndarray | None:
    """Longer horizontal axis of a point set (None when it has too few points)."""
    if points.shape[0] < 10:
        return None
    flat = points - np.outer(points @ up, up)
    c = flat - flat.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    return vecs[:, -1]


def localize(
    model: OrientedPoints,
    scene_points_W: np.ndarray,
    gross_position_W: np.ndarray,
    camera_center_W: np.ndarray,
    table_plane: TablePlane | None = None,
    *,
    config: RegistrationConfig | None = None,
    top_height: float | None = None,
    occluders_W: np.ndarray | None = None,
    stacked: bool = False,
) -> RegistrationResult:
    """Localize an object from its gross position: 3DTM from three orthogonal poses [paper].

    The range points are cropped to an upright cylinder about the gross position (radius:
    the model's radius plus ``crop_margin``; height: twice the radius plus the margin) and,
    with a table plane, to points at least ``table_clearance`` above it.

    Parameters
    ----------
    model : OrientedPoints
        The object's oriented surface points.
    scene_points_W : (s, 3) float
        Range points, world frame, metres.
    gross_position_W : (3,) float
        Gross position on the table (e.g. a "taken" region's centroid), metres.
    camera_center_W : (3,) float
        Range sensor position, metres.
    table_plane : TablePlane, optional
        The table; default the horizontal plane through the gross position (table points are
        then kept).
    config : RegistrationConfig, optional
    top_height : float, optional
        Height of the object's top above the support before it was moved (a taken region's
        ``top_height``), metres: among the accepted fits, only those whose top comes nearest
        to it (within ``config.top_height_slack``) compete on the selection key.
    occluders_W : (o, 3) float, optional
        As for :func:`register`.
    stacked : bool
        The object may stand on another one (a cap on its jar) with its top at
        ``top_height``: each initial pose is also tried raised to that top, and the crop
        reaches it [ours].

    Returns
    -------
    RegistrationResult
        ``initial_index`` refers to :func:`initial_poses` order (then the raised poses, in
        the same order, when ``stacked``).
    """
    cfg = config or RegistrationConfig()
    if not isinstance(model, OrientedPoints):
        raise GrasptraceError(f"model: expected OrientedPoints, found {type(model).__name__}")
    scene, warnings = _check_scene(scene_points_W)
    g = _check_vector(gross_position_W, "gross_position_W")
    camera = _check_vector(camera_center_W, "camera_center_W")
    up, height = _support(g, table_plane)
    radius = _model_radius(model)
    centre = g - (g @ up - height) * up
    if stacked and top_height is None:
        raise GrasptraceError("stacked localization needs the top_height of the stack")
    reach = top_height if stacked else None
    crop = _crop(scene, centre, up, radius, cfg.crop_margin, table_plane, cfg.table_clearance,
                 reach)  # fmt: skip
    # The footprint's heading from the points above the support only (without a table
    # plane the crop keeps the table, whose disc has no heading).
    above = crop[crop @ up - height >= cfg.table_clearance]
    heading = _heading(above, up) if cfg.align_yaw_to_scene else None
    inits = initial_poses(model, g, table_plane, heading, cfg.yaw_offsets_deg)
    if stacked:
        # The same poses lifted so that their tops reach the stack's top.
        tops = np.array([(apply_transform(T, model.points) @ up).max() - height for T in inits])
        lift = top_height - tops
        raised = inits[lift > cfg.table_clearance].copy()
        raised[:, :3, 3] += lift[lift > cfg.table_clearance, None] * up
        inits = np.concatenate([inits, raised])
    if crop.shape[0] < cfg.min_correspondences:
        return RegistrationResult(
            T_W_O=inits[0],
            rms=None,
            inlier_fraction=0.0,
            iterations=0,
            converged=False,
            sigma_final=float(cfg.sigma_end),
            cost=float(lorentzian(cfg.min_association_distance, cfg.sigma_end)),
            n_visible=0,
            n_inliers=0,
            initial_index=0,
            rms_truncated=float(cfg.inlier_k * cfg.sigma_end),
            candidate_score=np.full(inits.shape[0], np.inf),
            candidate_inlier_fraction=np.zeros(inits.shape[0]),
            warnings=warnings
            + (
                f"3DTM failed: only {crop.shape[0]} range points above the table within "
                f"{(radius + cfg.crop_margin) * 1000:.0f} mm of the gross position "
                f"{np.round(g, 3).tolist()} (expected at least {cfg.min_correspondences})",
            ),
        )
    if top_height is None:
        result = register(model, crop, inits, camera, cfg, occluders_W)
    else:
        result = _register_by_top(
            model, crop, inits, camera, cfg, up, height, top_height, occluders_W
        )
    if warnings:
        result = _with_warnings(result, warnings)
    return result


def _register_by_top(
    model: OrientedPoints,
    crop: np.ndarray,
    inits: np.ndarray,
    camera: np.ndarray,
    cfg: RegistrationConfig,
    up: np.ndarray,
    height: float,
    top_height: float,
    occluders_W: np.ndarray | None,
) -> RegistrationResult:
    """3DTM from each start; among the converged fits, those whose top comes nearest to
    ``top_height`` (within ``cfg.top_height_slack``) compete on the selection key."""
    if not np.isfinite(top_height):
        raise GrasptraceError(f"top_height: expected a finite height in m, found {top_height}")
    starts = _fit_starts(model, crop, inits, camera, cfg, occluders_W)
    fits = starts.fits
    heights = [apply_transform(f.T, model.points) @ up - height for f in fits]
    miss = np.abs(np.array([h.max() for h in heights]) - top_height)
    ok = starts.accepted & np.array([f.level_converged for f in fits])  # converged fits
    # A fit whose top misses the measured one by far fits something else (a key laid flat on
    # the holder it stood in).
    ok &= miss <= cfg.top_height_tolerance
    if not ok.any():
        # [ours] No fit held (a thin blade seen edge-on leaves a few points, too few for the
        # model's visible side): the resting pose whose top matches the region's is the best
        # guess, better than a fit that wandered off without support.
        posed = [apply_transform(T, model.points) @ up - height for T in inits]
        init_tops = np.array([p.max() for p in posed])
        init_miss = np.abs(init_tops - top_height)
        # Standing on the table beats floating on a guessed stack when both reach the top.
        on_table = np.array([abs(p.min()) <= cfg.table_clearance for p in posed])
        pool = on_table & (init_miss <= cfg.top_height_tolerance)
        pool = pool if pool.any() else np.ones(len(inits), dtype=bool)
        best = int(np.flatnonzero(pool)[np.argmin(init_miss[pool])])
        why = fits[best].failed or "no start converged with enough inliers"
        sc = starts.score_at(inits[best])  # what the data say of the pose kept
        return dataclasses.replace(
            _result(starts, best, cfg),
            T_W_O=inits[best].copy(),
            converged=False,
            **{f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)},
            warnings=starts.warnings + (
                f"3DTM found no fit ({why}): kept the resting pose whose top "
                f"({init_tops[best] * 1000:.0f} mm) matches the measured one "
                f"({top_height * 1000:.0f} mm)",
            ),
        )  # fmt: skip
    pool = ok.copy()
    pool &= miss <= miss[pool].min() + cfg.top_height_slack
    # ... and of those, the ones resting on the support (the object stood there).
    gaps = np.array([abs(h.min()) for h in heights])
    pool &= gaps <= gaps[pool].min() + cfg.support_slack
    best = int(np.flatnonzero(pool)[np.argmin(starts.key[pool])])
    return _result(starts, best, cfg)


def _with_warnings(result: RegistrationResult, extra: tuple[str, ...]) -> RegistrationResult:
    fields = dict(result.__dict__)
    fields["warnings"] = tuple(extra) + result.warnings
    return RegistrationResult(**fields)


def _coverage(
    result: RegistrationResult,
    model: OrientedPoints,
    scene: np.ndarray,
    camera: np.ndarray,
    cfg: RegistrationConfig,
) -> float:
    """Fraction of scene points within the inlier band of the fitted model's visible surface."""
    if scene.shape[0] == 0:
        return 0.0
    p, n = _posed(result.T_W_O, model.points, model.normals)
    vis = _visible(p, n, camera, cfg.score_visibility_cos)
    if not vis.any():
        return 0.0
    p, n = p[vis], n[vis]
    d, j = cKDTree(p).query(scene, distance_upper_bound=1.5 * model.spacing)
    ok = np.isfinite(d)
    z = np.einsum("ij,ij->i", n[j[ok]], scene[ok] - p[j[ok]])
    return float((np.abs(z) < cfg.inlier_k * cfg.sigma_end).sum() / scene.shape[0])


def _remoteness(
    result: RegistrationResult, model: OrientedPoints, near: np.ndarray | None
) -> float:
    """Mean distance of the points ``near`` (k, 3) to the fitted model's surface (0 without)."""
    if near is None:
        return 0.0
    surface = apply_transform(result.T_W_O, model.points)
    return float(cKDTree(surface).query(near)[0].mean())


def localize_best(
    models: dict[str, OrientedPoints],
    scene_points_W: np.ndarray,
    gross_position_W: np.ndarray,
    camera_center_W: np.ndarray,
    table_plane: TablePlane | None = None,
    *,
    config: RegistrationConfig | None = None,
    top_height: float | None = None,
    occluders_W: np.ndarray | None = None,
    stacked: bool = False,
    near_W: np.ndarray | None = None,
    free_space: ElevationMap | None = None,
) -> ModelChoice:
    """Localize each of several object models and keep the one that fits best [ours].

    The score of a model is the harmonic mean of its inlier fraction (how much of the model
    the data confirm) and its coverage (how much of the range data near the gross position,
    above the table, the fitted model explains), so that neither a small model fitting a
    patch of a large object nor a large model overlapping a small one wins. Converged fits
    rank before non-converged ones.

    Parameters
    ----------
    models : dict of str to OrientedPoints
        Candidate object models by name (at least one).
    scene_points_W, gross_position_W, camera_center_W, table_plane, config
        As for :func:`localize`.
    top_height, occluders_W, stacked : optional
        As for :func:`localize`.
    near_W : (k, 3) float, optional
        Points the object is known to be at (the fingertips that grasped it): among the
        converged fits, the model whose surface is nearest to them on average wins [ours: a
        cap turned on its jar is otherwise outscored by the jar, which explains more of the
        range points].
    free_space : ElevationMap, optional
        The map of the range image the scene points come from: when no model converged, the
        kept poses that the image saw through least rank first, after reaching the top and
        standing on the table [ours: a key standing in its holder gives too few points to
        fit; the holder's pose raised to the key's top was preferred for the points of the
        holder it overlaps, though the camera saw below it].

    Returns
    -------
    ModelChoice
    """
    cfg = config or RegistrationConfig()
    if not models:
        raise GrasptraceError("models: expected at least one object model, found none")
    scene, _ = _check_scene(scene_points_W)
    g = _check_vector(gross_position_W, "gross_position_W")
    camera = _check_vector(camera_center_W, "camera_center_W")
    near = None
    if near_W is not None:
        near = np.asarray(near_W, dtype=float).reshape(-1, 3)
        near = near[np.all(np.isfinite(near), axis=1)]
        if near.shape[0] == 0:
            raise GrasptraceError("near_W: expected finite points, found none")
    up, height = _support(g, table_plane)
    centre = g - (g @ up - height) * up
    radius = max(_model_radius(m) for m in models.values())
    common = _crop(scene, centre, up, radius, cfg.crop_margin, table_plane, cfg.table_clearance,
                   top_height if stacked else None)  # fmt: skip

    results: dict[str, RegistrationResult] = {}
    scores: dict[str, float] = {}
    for name, model in models.items():  # a handful of models: not a hot loop
        res = localize(model, scene, g, camera, table_plane, config=cfg, top_height=top_height,
                       occluders_W=occluders_W, stacked=stacked)  # fmt: skip
        cov = _coverage(res, model, common, camera, cfg)
        f = res.inlier_fraction
        results[name] = res
        scores[name] = 0.0 if f + cov == 0 else 2.0 * f * cov / (f + cov)
    if top_height is not None and not any(r.converged for r in results.values()):
        # [ours] No model fitted: the one whose (fallback) pose best matches the taken
        # region's top height, rather than the best of meaningless scores.
        def rank(k: str) -> tuple:
            h = apply_transform(results[k].T_W_O, models[k].points) @ up - height
            miss = abs(float(h.max()) - top_height)
            # reaching the top, standing on the table, what the data confirm, then nearest
            # the fingertips
            far = miss > cfg.top_height_tolerance
            floating = abs(float(h.min())) > cfg.table_clearance
            seen_through = 0.0
            if free_space is not None:
                seen_through = free_space_violation(
                    free_space, apply_transform(results[k].T_W_O, models[k].points),
                    cfg.free_space_tolerance,
                )  # fmt: skip
            return (far, floating, seen_through, -results[k].inlier_fraction,
                    _remoteness(results[k], models[k], near), miss)  # fmt: skip

        best = min(results, key=rank)
    elif near is not None and any(r.converged for r in results.values()):
        best = min(
            (k for k in results if results[k].converged),
            key=lambda k: _remoteness(results[k], models[k], near),
        )
    else:
        best = max(results, key=lambda k: (results[k].converged, scores[k]))
    warnings: tuple[str, ...] = ()
    if not results[best].converged:
        warnings = (
            f"no object model converged at {np.round(g, 3).tolist()}; kept '{best}' "
            f"(score {scores[best]:.2f}) but its pose is unreliable",
        )
    return ModelChoice(best, results[best], scores, results, warnings)
