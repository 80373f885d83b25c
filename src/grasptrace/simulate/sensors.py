"""Sensor models: true hand signals on a fine clock to glove and tracker streams.

Each sensor samples on its own clock (own rate, start time, timestamp jitter, optional
latency), adds its own errors and loses some rows, as real CyberGlove and Polhemus/Ascension
streams do:

- glove: Gaussian noise, a fixed per-sensor calibration offset, and the 8-bit ADC of a
  CyberGlove (``angle_deg = gain * (raw - offset)``, raw an integer 0-255, saturating);
- tracker: Gaussian position and orientation noise, and an orientation bias: either slowly
  varying with a random axis, such as metal near a magnetic tracker produces
  (:func:`metal_bias`), or the error the paper's Pass 2 is built for: at every grasp a rotation
  of a few degrees whose axis makes the measured hand penetrate the grasped object
  (:func:`penetrating_rotvec`, :func:`hold_bias`).

Truth is interpolated to the sample instants: linearly for angles and positions, by spherical
interpolation for orientations.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from grasptrace.errors import GrasptraceError
from grasptrace.units import LENGTH_UNITS, RECORDING_LENGTH_UNITS
from grasptrace.writer import GloveStream, TrackerStream

__all__ = [
    "sample_times",
    "sample_glove",
    "sample_tracker",
    "metal_bias",
    "penetrating_rotvec",
    "hold_bias",
    "DEFAULT_GLOVE_GAIN_DEG",
    "DEFAULT_GLOVE_OFFSET",
    "POSITION_SCALE",
]

# CyberGlove-like ADC: 8 bits (adc_bits); ~0.6 deg per count over 255 counts spans -38 deg
# .. +115 deg.
DEFAULT_GLOVE_GAIN_DEG = 0.6
DEFAULT_GLOVE_OFFSET = 64.0
# metres -> file units
POSITION_SCALE = {u: 1.0 / LENGTH_UNITS[u] for u in RECORDING_LENGTH_UNITS}  # units per metre


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _check_truth(t_true: np.ndarray, values: np.ndarray, what: str) -> None:
    if t_true.ndim != 1 or len(t_true) < 2:
        raise GrasptraceError(
            f"{what}: expected t_true of shape (n,), n >= 2, found {t_true.shape}"
        )
    if not np.all(np.diff(t_true) > 0) or not np.all(np.isfinite(t_true)):
        raise GrasptraceError(f"{what}: expected finite, strictly increasing t_true")
    if values.shape[0] != len(t_true):
        raise GrasptraceError(
            f"{what}: expected {len(t_true)} true samples (one per t_true), found {values.shape[0]}"
        )
    if not np.all(np.isfinite(values)):
        raise GrasptraceError(f"{what}: expected finite true values, found NaN or inf")


def sample_times(
    t_true: np.ndarray,
    rate_hz: float,
    *,
    start_offset_s: float = 0.0,
    jitter_fraction: float = 0.05,
    latency_s: float = 0.0,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A sensor's own clock over the span of the truth.

    Parameters
    ----------
    t_true : (n,) float
        Truth clock, s.
    rate_hz : float
        Nominal sensor rate, Hz.
    start_offset_s : float
        First sample at ``t_true[0] + start_offset_s``, s (>= 0).
    jitter_fraction : float
        Timestamp jitter std as a fraction of the period (clipped to +-0.45 period, so the
        timestamps stay strictly increasing).
    latency_s : float
        The sensor reports at timestamp t what happened at t - latency, s.
    rng : numpy Generator, int or None

    Returns
    -------
    t : (m,) float
        Recorded timestamps, s.
    t_measured : (m,) float
        Instants at which the truth is sampled (``t - latency_s``), within the truth span.
    """
    if not rate_hz > 0 or start_offset_s < 0 or not 0 <= jitter_fraction:
        raise GrasptraceError(
            f"sample_times: expected rate_hz > 0, start_offset_s >= 0, jitter_fraction >= 0, "
            f"found {rate_hz}, {start_offset_s}, {jitter_fraction}"
        )
    gen = _rng(rng)
    period = 1.0 / rate_hz
    t0 = t_true[0] + start_offset_s + max(latency_s, 0.0)
    t_end = t_true[-1] + min(latency_s, 0.0)
    n = int(np.floor((t_end - t0) / period + 1e-9)) + 1
    if n < 1:
        raise GrasptraceError(
            f"sample_times: the truth spans {t_true[-1] - t_true[0]:.3f} s, shorter than the "
            f"start offset {start_offset_s} s"
        )
    jitter = np.clip(jitter_fraction * gen.standard_normal(n), -0.45, 0.45) * period
    t = t0 + np.arange(n) * period + jitter
    t_meas = t - latency_s
    keep = (t_meas >= t_true[0]) & (t_meas <= t_true[-1])
    return t[keep], t_meas[keep]


def _interp_columns(t_true: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, k) columns at times t (inside the span), vectorized."""
    i = np.clip(np.searchsorted(t_true, t, side="right") - 1, 0, len(t_true) - 2)
    a = ((t - t_true[i]) / (t_true[i + 1] - t_true[i]))[:, None]
    return (1.0 - a) * values[i] + a * values[i + 1]


def _drop_rows(n: int, drop_fraction: float, gen: np.random.Generator) -> np.ndarray:
    """Mask keeping all but round(drop_fraction * n) rows chosen at random (first row kept)."""
    if not 0.0 <= drop_fraction < 1.0:
        raise GrasptraceError(f"expected 0 <= drop_fraction < 1, found {drop_fraction}")
    keep = np.ones(n, dtype=bool)
    k = int(round(drop_fraction * n))
    if k > 0 and n > 1:
        keep[1 + gen.choice(n - 1, size=min(k, n - 1), replace=False)] = False
    return keep


def sample_glove(
    t_true: np.ndarray,
    glove_rad_true: np.ndarray,
    *,
    rate_hz: float = 90.0,
    noise_deg: float = 2.0,
    start_offset_s: float = 0.0,
    drop_fraction: float = 0.0,
    rng: np.random.Generator | int | None = None,
    units: str = "deg",
    gain: np.ndarray | float | None = None,
    offset: np.ndarray | float | None = None,
    calibration_offset_deg: float = 1.0,
    adc_bits: int | None = 8,
    jitter_fraction: float = 0.05,
    latency_s: float = 0.0,
) -> GloveStream:
    """Glove readings as a CyberGlove would report the true joint angles.

    Parameters
    ----------
    t_true : (n,) float
        Truth clock, s.
    glove_rad_true : (n, 18) or (n, 22) float
        True sensor angles, rad, in the column order of hand-model.md.
    rate_hz : float
        Glove rate, Hz (60-120 for a CyberGlove).
    noise_deg : float
        Per-sample Gaussian noise std, degrees.
    start_offset_s : float
        Delay of the first glove sample after ``t_true[0]``, s.
    drop_fraction : float
        Fraction of rows removed (lost packets).
    rng : numpy Generator, int or None
    units : str
        ``"deg"``, ``"rad"`` or ``"raw"`` (ADC counts with ``gain``/``offset`` declared).
    gain, offset : (k,) float or float, optional
        ADC calibration: ``angle_deg = gain * (raw - offset)``. Default
        ``DEFAULT_GLOVE_GAIN_DEG`` deg/count and ``DEFAULT_GLOVE_OFFSET`` counts per sensor.
    calibration_offset_deg : float
        Std of a fixed per-sensor calibration error (drawn once), degrees.
    adc_bits : int or None
        Quantize through an ADC of this many bits (saturating); None keeps continuous values
        (then ``units="raw"`` gives fractional counts).
    jitter_fraction, latency_s : float
        Clock model, see :func:`sample_times`.

    Returns
    -------
    GloveStream
        Rows at the glove's timestamps, dropped rows removed.
    """
    t_true = np.asarray(t_true, dtype=float)
    truth = np.asarray(glove_rad_true, dtype=float)
    if truth.ndim != 2 or truth.shape[1] not in (18, 22):
        raise GrasptraceError(
            "sample_glove: expected glove_rad_true of shape (n, 18) or (n, 22), "
            f"found {truth.shape}"
        )
    _check_truth(t_true, truth, "sample_glove")
    if units not in ("deg", "rad", "raw"):
        raise GrasptraceError(
            f"sample_glove: expected units 'deg', 'rad' or 'raw', found {units!r}"
        )
    gen = _rng(rng)
    k = truth.shape[1]
    gain_v = np.broadcast_to(
        np.asarray(DEFAULT_GLOVE_GAIN_DEG if gain is None else gain, dtype=float), (k,)
    ).copy()
    offset_v = np.broadcast_to(
        np.asarray(DEFAULT_GLOVE_OFFSET if offset is None else offset, dtype=float), (k,)
    ).copy()
    if np.any(gain_v == 0):
        raise GrasptraceError("sample_glove: expected non-zero gain for every sensor")

    t, t_meas = sample_times(
        t_true,
        rate_hz,
        start_offset_s=start_offset_s,
        jitter_fraction=jitter_fraction,
        latency_s=latency_s,
        rng=gen,
    )
    calib = calibration_offset_deg * gen.standard_normal(k)
    deg = np.degrees(_interp_columns(t_true, truth, t_meas)) + calib
    deg = deg + noise_deg * gen.standard_normal(deg.shape)
    raw = deg / gain_v + offset_v
    if adc_bits is not None:
        raw = np.clip(np.rint(raw), 0, 2**adc_bits - 1)
    keep = _drop_rows(len(t), drop_fraction, gen)
    t, raw = t[keep], raw[keep]
    if units == "raw":
        return GloveStream(t=t, values=raw, sensors=k, units="raw", gain=gain_v, offset=offset_v)
    deg = gain_v * (raw - offset_v)
    values = np.radians(deg) if units == "rad" else deg
    return GloveStream(t=t, values=values, sensors=k, units=units)


def metal_bias(
    positions_W: np.ndarray,
    metal_centres_W: np.ndarray,
    max_deg: float = 4.0,
    radius_m: float = 0.15,
    rng: np.random.Generator | int | None = None,
    *,
    t: np.ndarray | None = None,
    drift_deg: float = 20.0,
    drift_period_s: float = 30.0,
) -> np.ndarray:
    """Orientation bias of a magnetic tracker near metal: smooth, growing near the metal.

    Each metal centre j distorts the field along a fixed random axis ``a_j``; its influence on
    a sensor at distance d is ``1 / (1 + (d / radius_m)³)`` (dipole-like fall-off: 1 at the
    centre, 1/2 at ``radius_m``). With ``t`` given the axes wander slowly (a rotation of up to
    ``drift_deg`` about a perpendicular axis, period ``drift_period_s``) as the magnetic
    environment drifts. The summed rotation vector is clipped to ``max_deg``.

    Parameters
    ----------
    positions_W : (n, 3) float
        Sensor positions, m (any fixed frame shared with the centres).
    metal_centres_W : (j, 3) or (n, j, 3) float
        Metal centres, fixed or per sample (a metal object that moves), m.
    max_deg : float
        Bias magnitude at a metal centre, and its bound, degrees.
    radius_m : float
        Distance at which the bias is half its maximum, m.
    rng : numpy Generator, int or None
        Draws the axes and drift phases.
    t : (n,) float, optional
        Sample times, s; enables the slow drift.
    drift_deg, drift_period_s : float
        Drift amplitude (deg) of each axis and its period (s).

    Returns
    -------
    (n, 3) float
        Bias rotation vectors, rad, norm <= ``radians(max_deg)``. :func:`sample_tracker`
        applies them in the source frame (the axes are random, so the frame is immaterial).
    """
    gen = _rng(rng)
    p = np.asarray(positions_W, dtype=float)
    c = np.asarray(metal_centres_W, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise GrasptraceError(f"metal_bias: expected positions_W (n, 3), found {p.shape}")
    if c.ndim == 2:
        c = np.broadcast_to(c, (len(p),) + c.shape)
    if c.ndim != 3 or c.shape[0] != len(p) or c.shape[2] != 3:
        raise GrasptraceError(
            f"metal_bias: expected metal_centres_W (j, 3) or ({len(p)}, j, 3), found {c.shape}"
        )
    j = c.shape[1]
    axes = gen.standard_normal((j, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # A unit vector perpendicular to each axis, the pivot of its drift.
    perp = np.cross(axes, gen.standard_normal((j, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    phase = gen.uniform(0, 2 * np.pi, j)
    if t is None:
        axes_t = np.broadcast_to(axes, (len(p), j, 3))
    else:
        t = np.asarray(t, dtype=float)
        if t.shape != (len(p),):
            raise GrasptraceError(f"metal_bias: expected t of shape ({len(p)},), found {t.shape}")
        ang = np.radians(drift_deg) * np.sin(2 * np.pi * t[:, None] / drift_period_s + phase)
        rot = Rotation.from_rotvec((ang[:, :, None] * perp[None]).reshape(-1, 3))
        axes_t = rot.apply(np.tile(axes, (len(p), 1))).reshape(len(p), j, 3)
    d = np.linalg.norm(p[:, None, :] - c, axis=2)
    weight = 1.0 / (1.0 + (d / radius_m) ** 3)
    v = np.einsum("nj,nji->ni", weight, axes_t)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    v = v / np.maximum(norm, 1.0)  # overlapping centres must not add beyond the bound
    return np.radians(max_deg) * v


def penetrating_rotvec(
    segments,
    pivot_W: np.ndarray,
    object_points_W: np.ndarray,
    angle_rad: float,
    *,
    min_penetration: float = 0.001,
    n_axes: int = 64,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, float]:
    """A tracker orientation error of a given angle whose axis makes the hand penetrate.

    The paper's premise for Pass 2 is that the measured hand intersects the object at almost
    every grasp (a magnetic tracker near metal, glove drift): the error is not random with
    respect to the grasp, since a hand that touches an object penetrates it for most
    directions of a rotation about the wrist. ``n_axes`` random axes are tried at
    ``angle_rad`` about the pivot; one of those that push some object point deeper than
    ``min_penetration`` inside the hand is drawn at random (all equally likely: people hold
    objects in every orientation relative to the field); if none does, the deepest.

    Parameters
    ----------
    segments : grasptrace.hand.HandSegments
        The TRUE hand at the grasp, one frame (n == 1), in W.
    pivot_W : (3,) float
        The tracker sensor's position, m: the measured hand is the true one rotated about it.
    object_points_W : (m, 3) float
        The grasped object's surface points in W at the grasp, m.
    angle_rad : float
        Error magnitude, rad.
    min_penetration : float
        Depth (m) an axis must reach to count as penetrating.
    n_axes : int
        Random axes tried.
    rng : numpy Generator, int or None

    Returns
    -------
    rotvec_W : (3,) float
        The error as a rotation vector in W, rad (norm ``angle_rad``).
    penetration : float
        Deepest object point inside the rotated hand, m (>= 0).
    """
    from grasptrace.proximity import segment_surface_distances
    from grasptrace.transforms import make_transform

    gen = _rng(rng)
    if not (np.isfinite(angle_rad) and angle_rad >= 0) or n_axes < 1:
        raise GrasptraceError(
            f"penetrating_rotvec: expected angle_rad >= 0 and n_axes >= 1, found {angle_rad}, "
            f"{n_axes}"
        )
    pivot = np.asarray(pivot_W, dtype=float)
    axes = gen.standard_normal((n_axes, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    R = Rotation.from_rotvec(angle_rad * axes).as_matrix()
    T = np.stack([make_transform(r, pivot - r @ pivot) for r in R])  # rotation about the pivot
    # The one frame repeated, one copy per axis, each rotated by its own candidate error.
    frames = dataclasses.replace(
        segments,
        **{
            f: np.repeat(getattr(segments, f)[:1], n_axes, axis=0)
            for f in ("a", "b", "palm", "valid", "pad", "lateral")
        },
    )
    rotated = frames.transformed(T)
    d = segment_surface_distances(rotated, np.asarray(object_points_W, dtype=float))
    depth = np.maximum(-np.min(d.reshape(n_axes, -1), axis=1), 0.0)
    ok = np.flatnonzero(depth > min_penetration)
    i = int(gen.choice(ok)) if ok.size else int(np.argmax(depth))
    return angle_rad * axes[i], float(depth[i])


def hold_bias(
    t: np.ndarray,
    windows: np.ndarray,
    rotvecs: np.ndarray,
    *,
    ramp_s: float = 0.5,
    positions_W: np.ndarray | None = None,
    ramp_m: float | None = None,
) -> np.ndarray:
    """A tracker error present over each grasp, fading in before it and out after it.

    The metal of a grasped object (or the field distortion near it) acts on the sensor while
    the hand is at the object: the error of grasp k is ``rotvecs[k]`` from its grasp to its
    release. Before the grasp and after the release it fades (a smooth step): over ``ramp_s``
    in time, or, with ``positions_W`` and ``ramp_m``, with the sensor's distance from where it
    was at the grasp (before) or at the release (after), gone ``ramp_m`` away. The distance
    form is the physical one: a magnetic tracker's error near metal is a function of the
    sensor's position relative to the metal, so a hand that has arrived at the object and is
    still closing its fingers carries the grasp's error already. Where windows' fades overlap
    the later grasp's error wins.

    Parameters
    ----------
    t : (n,) float
        Times, s.
    windows : (k, 2) float
        Grasp and release time of each grasp, s.
    rotvecs : (k, 3) float
        Each grasp's error as a rotation vector, rad.
    ramp_s : float
        Fade-in and fade-out time, s (> 0), without ``positions_W``.
    positions_W : (n, 3) float, optional
        The sensor's positions at ``t``, m.
    ramp_m : float, optional
        With ``positions_W``: the distance over which the error fades, m (> 0). Each grasp's
        fade is confined to the time between the neighbouring grasps.

    Returns
    -------
    (n, 3) float
        Bias rotation vectors, rad.
    """
    t = np.asarray(t, dtype=float)
    win = np.asarray(windows, dtype=float).reshape(-1, 2)
    rv = np.asarray(rotvecs, dtype=float).reshape(-1, 3)
    if len(win) != len(rv) or not ramp_s > 0:
        raise GrasptraceError(
            f"hold_bias: expected as many windows as rotation vectors and ramp_s > 0, found "
            f"{len(win)}, {len(rv)}, {ramp_s}"
        )
    by_distance = positions_W is not None
    if by_distance:
        p = np.asarray(positions_W, dtype=float)
        if p.shape != (len(t), 3) or ramp_m is None or not ramp_m > 0:
            raise GrasptraceError(
                f"hold_bias: expected positions_W of shape ({len(t)}, 3) and ramp_m > 0, found "
                f"{p.shape}, {ramp_m!r}"
            )
    out = np.zeros((len(t), 3))
    for i, ((t0, t1), v) in enumerate(zip(win, rv, strict=True)):  # a few grasps per recording
        if by_distance:
            i0 = min(int(np.searchsorted(t, t0)), len(t) - 1)
            i1 = min(int(np.searchsorted(t, t1)), len(t) - 1)
            rise = 1.0 - np.linalg.norm(p - p[i0], axis=1) / ramp_m
            fall = 1.0 - np.linalg.norm(p - p[i1], axis=1) / ramp_m
            w = np.where(t < t0, rise, np.where(t > t1, fall, 1.0))
            w = np.clip(w, 0.0, 1.0)
            lo = win[i - 1, 1] if i > 0 else -np.inf
            hi = win[i + 1, 0] if i + 1 < len(win) else np.inf
            w[(t <= lo) | (t >= hi)] = 0.0
        else:
            rise = np.clip((t - (t0 - ramp_s)) / ramp_s, 0.0, 1.0)
            fall = np.clip(((t1 + ramp_s) - t) / ramp_s, 0.0, 1.0)
            w = np.minimum(rise, fall)
        w = w * w * (3.0 - 2.0 * w)  # smoothstep
        inside = w > 0
        out[inside] = w[inside, None] * v
    return out


def sample_tracker(
    t_true: np.ndarray,
    T_source_sensor_true: np.ndarray,
    *,
    rate_hz: float = 60.0,
    position_noise_m: float = 0.001,
    orientation_noise_deg: float = 0.3,
    bias: np.ndarray | Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    start_offset_s: float = 0.0,
    drop_fraction: float = 0.0,
    rng: np.random.Generator | int | None = None,
    position_units: str = "cm",
    orientation: str = "azimuth-elevation-roll",
    T_world_source: np.ndarray | None = None,
    T_sensor_hand: np.ndarray | None = None,
    jitter_fraction: float = 0.05,
    latency_s: float = 0.0,
) -> TrackerStream:
    """Tracker readings of the true sensor pose in the source frame.

    Parameters
    ----------
    t_true : (n,) float
        Truth clock, s.
    T_source_sensor_true : (n, 4, 4) float
        True sensor poses in the source frame, metres.
    rate_hz : float
        Tracker rate, Hz (30-120).
    position_noise_m : float
        Per-axis Gaussian position noise std, m.
    orientation_noise_deg : float
        Per-axis std of the Gaussian rotation-vector noise, degrees.
    bias : (n, 3) float or callable, optional
        Orientation bias as rotation vectors (rad) in the source frame: an array on the truth
        clock (interpolated linearly to the sample instants), or a callable
        ``bias(t_measured (m,), T_source_sensor (m, 4, 4)) -> (m, 3)`` given the true
        (interpolated, noise-free) poses at the sample instants. Applied as
        ``R_measured = exp(bias) @ exp(noise) @ R_true``.
    start_offset_s : float
        Delay of the first tracker sample after ``t_true[0]``, s.
    drop_fraction : float
        Fraction of rows removed.
    rng : numpy Generator, int or None
    position_units : str
        ``"m"``, ``"cm"``, ``"mm"`` or ``"in"``.
    orientation : str
        ``"azimuth-elevation-roll"`` (degrees, intrinsic Z-Y'-X'') or ``"quaternion-wxyz"``
        (hemisphere kept continuous from row to row).
    T_world_source, T_sensor_hand : (4, 4) float, optional
        Calibration transforms passed through to the stream (identity by default).
    jitter_fraction, latency_s : float
        Clock model, see :func:`sample_times`.

    Returns
    -------
    TrackerStream
    """
    t_true = np.asarray(t_true, dtype=float)
    T = np.asarray(T_source_sensor_true, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise GrasptraceError(
            f"sample_tracker: expected T_source_sensor_true (n, 4, 4), found {T.shape}"
        )
    _check_truth(t_true, T.reshape(len(T), -1), "sample_tracker")
    if position_units not in POSITION_SCALE:
        raise GrasptraceError(
            f"sample_tracker: expected position_units in {tuple(POSITION_SCALE)}, found "
            f"{position_units!r}"
        )
    if orientation not in ("azimuth-elevation-roll", "quaternion-wxyz"):
        raise GrasptraceError(
            "sample_tracker: expected orientation 'azimuth-elevation-roll' or "
            f"'quaternion-wxyz', found {orientation!r}"
        )
    gen = _rng(rng)
    t, t_meas = sample_times(
        t_true,
        rate_hz,
        start_offset_s=start_offset_s,
        jitter_fraction=jitter_fraction,
        latency_s=latency_s,
        rng=gen,
    )
    m = len(t)
    pos_true = _interp_columns(t_true, T[:, :3, 3], t_meas)
    R_true = Slerp(t_true, Rotation.from_matrix(T[:, :3, :3]))(t_meas)
    pos = pos_true + position_noise_m * gen.standard_normal((m, 3))
    noise = Rotation.from_rotvec(np.radians(orientation_noise_deg) * gen.standard_normal((m, 3)))
    R = noise * R_true
    if bias is not None:
        if callable(bias):
            T_interp = np.zeros((m, 4, 4))
            T_interp[:, :3, :3] = R_true.as_matrix()
            T_interp[:, :3, 3] = pos_true
            T_interp[:, 3, 3] = 1.0
            b = np.asarray(bias(t_meas, T_interp), dtype=float)
        else:
            b_true = np.asarray(bias, dtype=float)
            if b_true.shape != (len(t_true), 3):
                raise GrasptraceError(
                    f"sample_tracker: expected bias of shape ({len(t_true)}, 3), "
                    f"found {b_true.shape}"
                )
            b = _interp_columns(t_true, b_true, t_meas)
        if b.shape != (m, 3) or not np.all(np.isfinite(b)):
            raise GrasptraceError(
                f"sample_tracker: expected a finite ({m}, 3) bias, found {b.shape}"
            )
        R = Rotation.from_rotvec(b) * R
    keep = _drop_rows(m, drop_fraction, gen)
    t, pos, R = t[keep], pos[keep], R[keep]
    if orientation == "azimuth-elevation-roll":
        ori = R.as_euler("ZYX", degrees=True)
    else:
        q = R.as_quat()[:, [3, 0, 1, 2]]
        # Keep neighbouring quaternions in one hemisphere (no sign flips between rows).
        flip = np.ones(len(q))
        flip[1:] = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
        flip[flip == 0] = 1.0
        q = q * np.cumprod(flip)[:, None]
        ori = q
    return TrackerStream(
        t=t,
        position=pos * POSITION_SCALE[position_units],
        orientation_values=ori,
        position_units=position_units,
        orientation=orientation,
        T_world_source=np.eye(4) if T_world_source is None else T_world_source,
        T_sensor_hand=np.eye(4) if T_sensor_hand is None else T_sensor_hand,
    )
