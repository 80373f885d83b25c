"""Motion profiles of a hand recording (analysis.md §1).

On the uniform timeline the analysis needs three profiles [paper]: the fingertip polygon area
A(t), the hand speed v(t) and the volume sweep rate R(t) = A(t)·v(t). This module also derives a
fourth one, the *finger motion* (how fast the fingertips move relative to each other), which the
segmentation uses to pick the grasp frame of least finger motion (analysis.md §2, [ours]), and
the hand's *height* (world z, up), which tells the segmentation a hand that rose off an object
it had set down (a release with no opening of the fingers, [ours]).

Missing data. A frame whose five tips are not all finite is *invalid* for the area and finger
motion; a frame whose hand origin is not finite is invalid for the speed. Invalid frames are
filled by linear interpolation in time between the nearest valid frames (held constant beyond the
first/last valid frame), so that the profiles never hold NaN; the masks ``tips_valid`` and
``origin_valid`` say which frames were measured, and a warning states how many were filled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from grasptrace.errors import ConfigError, GrasptraceError

__all__ = [
    "ProfileError",
    "ProfilesConfig",
    "Profiles",
    "compute_profiles",
    "fingertip_polygon_area",
    "check_uniform_timeline",
    "savgol_window",
    "smooth_rows",
]


class ProfileError(GrasptraceError):
    """The inputs of a motion-profile computation are malformed."""


@dataclass(frozen=True)
class ProfilesConfig:
    """Parameters of the motion profiles.

    Attributes
    ----------
    smoothing_s : float
        Savitzky–Golay window duration for the positions, s (analysis.md §1: about 0.2 s).
    smoothing_order : int
        Savitzky–Golay polynomial order.
    no_smoothing_rate_hz : float
        At or below this sampling rate positions are not smoothed (analysis.md §1: 5 Hz).
    uniform_tolerance : float
        Largest allowed relative deviation of a time step from the median step.
    """

    smoothing_s: float = 0.2
    smoothing_order: int = 2
    no_smoothing_rate_hz: float = 5.0
    uniform_tolerance: float = 1e-3

    def __post_init__(self) -> None:
        if not self.smoothing_s > 0.0:
            raise ConfigError(f"ProfilesConfig.smoothing_s must be > 0 s, found {self.smoothing_s}")
        if self.smoothing_order < 1:
            raise ConfigError(
                f"ProfilesConfig.smoothing_order must be >= 1, found {self.smoothing_order}"
            )


@dataclass(frozen=True)
class Profiles:
    """Motion profiles on the uniform timeline.

    Attributes
    ----------
    t : (n,) float
        Times, s (uniform).
    area : (n,) float
        Fingertip polygon area A(t), m².
    speed : (n,) float or None
        Hand speed v(t), m/s; None when the hand origin is unknown (wrist-local keypoints).
    sweep_rate : (n,) float or None
        Volume sweep rate R(t) = A·v, m³/s; None when the speed is None.
    finger_motion : (n,) float
        Root mean square rate of change of the ten fingertip-to-fingertip distances, m/s. It is
        invariant to rigid motions of the hand, so it measures finger articulation only.
    tips_valid : (n,) bool
        Frames whose five fingertips were all measured (others were interpolated).
    origin_valid : (n,) bool
        Frames whose hand origin was measured (all False when the origin is unknown).
    warnings : tuple of str
    height : (n,) float or None
        Height of the hand origin, m: its world z (smoothed like the speed), z pointing up
        away from the table (hand-model.md); None when the speed is None.
    """

    t: np.ndarray
    area: np.ndarray
    speed: np.ndarray | None
    sweep_rate: np.ndarray | None
    finger_motion: np.ndarray
    tips_valid: np.ndarray
    origin_valid: np.ndarray
    warnings: tuple[str, ...] = field(default=())
    height: np.ndarray | None = None

    @property
    def rate_hz(self) -> float:
        """Sampling rate of the timeline, Hz."""
        if self.t.size < 2:
            return float("inf")
        return float((self.t.size - 1) / (self.t[-1] - self.t[0]))


def check_uniform_timeline(t: np.ndarray, tolerance: float = 1e-3) -> float:
    """Check that ``t`` is a strictly increasing uniform timeline and return its step.

    Parameters
    ----------
    t : (n,) float
        Times, s; n >= 2.
    tolerance : float
        Largest allowed relative deviation of a step from the median step.

    Returns
    -------
    dt : float
        The median time step, s.

    Raises
    ------
    ProfileError
        If ``t`` is not 1-D, has fewer than 2 samples, is not finite, or is not uniform.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ProfileError(f"t must be a 1-D array of at least 2 times, found shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ProfileError(f"t must be finite, found {int(np.sum(~np.isfinite(t)))} non-finite")
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0.0:
        raise ProfileError(f"t must be strictly increasing, found median step {dt} s")
    worst = float(np.max(np.abs(steps - dt)) / dt)
    if worst > tolerance:
        raise ProfileError(
            f"t must be uniform (relative step deviation <= {tolerance}), found {worst:.3g} "
            f"at step {int(np.argmax(np.abs(steps - dt)))}"
        )
    return dt


def savgol_window(
    rate_hz: float, duration_s: float, order: int, no_smoothing_rate_hz: float
) -> int:
    """Odd Savitzky–Golay window length for a duration, or 0 when no smoothing applies.

    Parameters
    ----------
    rate_hz : float
        Sampling rate, Hz.
    duration_s : float
        Wanted window duration, s.
    order : int
        Polynomial order; a window must be longer than the order to smooth anything.
    no_smoothing_rate_hz : float
        At or below this rate no smoothing is done.

    Returns
    -------
    int
        Odd window length in samples, or 0 for "do not smooth".
    """
    if rate_hz <= no_smoothing_rate_hz:
        return 0
    w = int(round(duration_s * rate_hz))
    if w % 2 == 0:
        w += 1
    # A window of order + 1 samples reproduces the data exactly: no smoothing then.
    return w if w > order + 1 else 0


def fingertip_polygon_area(tips: np.ndarray) -> np.ndarray:
    """Area of the fingertip polygon, fanned from the tips' centroid.

    Parameters
    ----------
    tips : (n, 5, 3) float
        Fingertip positions (thumb, index, middle, ring, little), m.

    Returns
    -------
    area : (n,) float
        Sum of the five triangles (centroid, tip i, tip i+1), i cyclic, m². NaN where a tip is
        NaN (callers mask).
    """
    c = tips.mean(axis=1, keepdims=True)
    r = tips - c
    cross = np.cross(r, np.roll(r, -1, axis=1))
    return 0.5 * np.linalg.norm(cross, axis=2).sum(axis=1)


def _fill_invalid(t: np.ndarray, x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linearly interpolate rows of ``x`` at invalid frames (constant beyond the ends)."""
    if valid.all():
        return x
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat)
    tv = t[valid]
    for j in range(flat.shape[1]):  # loop over coordinates (<= 15), not frames
        out[:, j] = np.interp(t, tv, flat[valid, j])
    return out.reshape(x.shape)


def smooth_rows(x: np.ndarray, window: int, order: int) -> np.ndarray:
    """Savitzky–Golay smoothing along axis 0 (``x`` unchanged when ``window`` is 0 or longer
    than ``x``): the one smoothing of positions over time (analysis.md §1)."""
    if window == 0 or x.shape[0] < window:
        return x
    return savgol_filter(x, window, order, axis=0, mode="interp")


def compute_profiles(
    t: np.ndarray,
    tips_W: np.ndarray,
    origin_W: np.ndarray | None,
    config: ProfilesConfig = ProfilesConfig(),
) -> Profiles:
    """Compute the motion profiles A(t), v(t), R(t) and the finger motion.

    Parameters
    ----------
    t : (n,) float
        Uniform timeline, s.
    tips_W : (n, 5, 3) float
        Fingertips (thumb, index, middle, ring, little) in the world frame, m; NaN where missing.
        Any frame (the area and distances are invariant to rigid motion), so wrist-local tips
        work as well.
    origin_W : (n, 3) float or None
        Origin of the hand frame H in the world, m; NaN where missing. None or all-NaN for
        wrist-local keypoint input: speed and sweep rate are then None (with a warning).
    config : ProfilesConfig

    Returns
    -------
    Profiles

    Raises
    ------
    ProfileError
        On wrong shapes, a non-uniform timeline, or when no frame has all five tips.
    """
    t = np.asarray(t, dtype=float)
    dt = check_uniform_timeline(t, config.uniform_tolerance)
    n = t.size
    tips = np.asarray(tips_W, dtype=float)
    if tips.shape != (n, 5, 3):
        raise ProfileError(f"tips_W must have shape ({n}, 5, 3), found {tips.shape}")
    warnings: list[str] = []

    tips_valid = np.all(np.isfinite(tips), axis=(1, 2))
    n_tips = int(tips_valid.sum())
    if n_tips == 0:
        raise ProfileError("tips_W: no frame has all five fingertips; the area is undefined")
    if n_tips < n:
        warnings.append(
            f"{n - n_tips} of {n} frames miss a fingertip; their area and finger motion are "
            "linearly interpolated from the neighbouring measured frames"
        )
        tips = _fill_invalid(t, tips, tips_valid)

    rate = 1.0 / dt
    window = savgol_window(
        rate, config.smoothing_s, config.smoothing_order, config.no_smoothing_rate_hz
    )

    area = fingertip_polygon_area(tips)

    iu, ju = np.triu_indices(5, k=1)
    dists = np.linalg.norm(tips[:, iu] - tips[:, ju], axis=2)  # (n, 10)
    ddist = np.gradient(smooth_rows(dists, window, config.smoothing_order), dt, axis=0)
    finger_motion = np.sqrt(np.mean(ddist**2, axis=1))

    speed = None
    sweep = None
    height = None
    if origin_W is None:
        origin_valid = np.zeros(n, dtype=bool)
    else:
        origin = np.asarray(origin_W, dtype=float)
        if origin.shape != (n, 3):
            raise ProfileError(f"origin_W must have shape ({n}, 3), found {origin.shape}")
        origin_valid = np.all(np.isfinite(origin), axis=1)
    n_orig = int(origin_valid.sum())
    if n_orig < 2:
        warnings.append(
            "the hand origin is unknown (wrist-local input): hand speed and volume sweep rate "
            "are not available"
        )
    else:
        if n_orig < n:
            warnings.append(
                f"{n - n_orig} of {n} frames miss the hand origin; its position there is "
                "linearly interpolated from the neighbouring measured frames"
            )
            origin = _fill_invalid(t, origin, origin_valid)
        smooth = smooth_rows(origin, window, config.smoothing_order)
        vel = np.gradient(smooth, dt, axis=0)
        speed = np.linalg.norm(vel, axis=1)
        height = smooth[:, 2].copy()
        sweep = area * speed

    return Profiles(
        t=t,
        area=area,
        speed=speed,
        sweep_rate=sweep,
        finger_motion=finger_motion,
        tips_valid=tips_valid,
        origin_valid=origin_valid,
        warnings=tuple(warnings),
        height=height,
    )
