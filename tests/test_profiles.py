"""Tests of grasptrace.profiles: fingertip area, speed, sweep rate, finger motion, masks."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.errors import ConfigError
from grasptrace.profiles import (
    ProfileError,
    ProfilesConfig,
    compute_profiles,
    fingertip_polygon_area,
    savgol_window,
)
from grasptrace.transforms import rot_x, rot_z


def pentagon(radius: float, n: int = 1) -> np.ndarray:
    ang = 2 * np.pi * np.arange(5) / 5
    p = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(5)], axis=1)
    return np.broadcast_to(p, (n, 5, 3)).copy()


def test_area_of_regular_pentagon_and_invariance():
    r = 0.05
    truth = 2.5 * r**2 * np.sin(2 * np.pi / 5)
    tips = pentagon(r)
    assert fingertip_polygon_area(tips)[0] == pytest.approx(truth, rel=1e-12)
    R = rot_z(0.7)[:3, :3] @ rot_x(-1.1)[:3, :3]
    moved = tips @ R.T + np.array([0.3, -0.2, 1.0])
    assert fingertip_polygon_area(moved)[0] == pytest.approx(truth, rel=1e-12)


def test_area_non_planar_is_sum_of_fan_triangles():
    tips = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0.5], [0, 1, 0], [-0.5, 0.5, -0.5]]], float)
    c = tips[0].mean(axis=0)
    want = sum(
        0.5 * np.linalg.norm(np.cross(tips[0, i] - c, tips[0, (i + 1) % 5] - c)) for i in range(5)
    )
    assert fingertip_polygon_area(tips)[0] == pytest.approx(want, rel=1e-12)


def test_speed_of_linear_motion_is_exact_and_sweep_rate_is_product():
    t = np.arange(0, 3, 0.01)
    vel = np.array([0.3, -0.4, 0.0])
    origin = t[:, None] * vel
    tips = origin[:, None, :] + pentagon(0.04, t.size)
    prof = compute_profiles(t, tips, origin)
    np.testing.assert_allclose(prof.speed, 0.5, rtol=1e-9)
    np.testing.assert_allclose(prof.sweep_rate, prof.area * prof.speed)
    # Rigid motion of the whole hand: no finger motion.
    np.testing.assert_allclose(prof.finger_motion, 0.0, atol=1e-9)
    assert prof.warnings == ()
    assert prof.rate_hz == pytest.approx(100.0)


def test_speed_of_sinusoid_interior():
    # SG order 2 over 0.2 s barely bends a 0.5 Hz motion: interior speed within 1 %.
    t = np.arange(0, 4, 0.01)
    w = 2 * np.pi * 0.5
    origin = np.stack([0.1 * np.sin(w * t), np.zeros_like(t), np.zeros_like(t)], axis=1)
    prof = compute_profiles(t, pentagon(0.04, t.size) + origin[:, None], origin)
    truth = np.abs(0.1 * w * np.cos(w * t))
    np.testing.assert_allclose(prof.speed[20:-20], truth[20:-20], atol=0.01 * 0.1 * w)


def test_no_smoothing_at_low_rates():
    assert savgol_window(5.0, 0.2, 2, 5.0) == 0
    assert savgol_window(100.0, 0.2, 2, 5.0) == 21
    assert savgol_window(20.0, 0.2, 2, 5.0) == 5
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 0.2)  # 5 Hz
    origin = rng.normal(0, 0.01, (t.size, 3))
    prof = compute_profiles(t, pentagon(0.04, t.size), origin)
    np.testing.assert_allclose(prof.speed, np.linalg.norm(np.gradient(origin, 0.2, axis=0), axis=1))


def test_finger_motion_of_opening_hand():
    # Pentagon radius grows at 0.01 m/s: every tip distance grows at 0.01 * chord / radius.
    t = np.arange(0, 2, 0.01)
    r = 0.04 + 0.01 * t
    tips = pentagon(1.0, t.size) * r[:, None, None]
    prof = compute_profiles(t, tips, None)
    chord = np.array([2 * np.sin(np.pi / 5)] * 5 + [2 * np.sin(2 * np.pi / 5)] * 5)
    want = 0.01 * np.sqrt(np.mean(chord**2))
    np.testing.assert_allclose(prof.finger_motion, want, rtol=1e-9)
    assert prof.speed is None and prof.sweep_rate is None
    assert not prof.origin_valid.any()
    assert any("origin is unknown" in w for w in prof.warnings)


def test_all_nan_origin_means_no_speed():
    t = np.arange(0, 1, 0.01)
    prof = compute_profiles(t, pentagon(0.04, t.size), np.full((t.size, 3), np.nan))
    assert prof.speed is None and prof.sweep_rate is None and prof.height is None


def test_height_is_the_hand_origins_world_z():
    # A hand rising at 0.1 m/s from 5 cm (SG order 2 reproduces a line exactly), with a missing
    # origin sample filled in between; the caller's array is not modified.
    t = np.arange(0, 2, 0.01)
    origin = np.stack([0.2 * t, np.zeros_like(t), 0.05 + 0.1 * t], axis=1)
    origin[50] = np.nan
    keep = origin.copy()
    prof = compute_profiles(t, origin[:, None, :] + pentagon(0.04, t.size), origin)
    np.testing.assert_allclose(prof.height, 0.05 + 0.1 * t, atol=1e-9)
    np.testing.assert_array_equal(np.isnan(origin), np.isnan(keep))


def test_missing_tips_are_interpolated_and_masked():
    t = np.arange(0, 2, 0.01)
    r = 0.04 + 0.01 * t
    tips = pentagon(1.0, t.size) * r[:, None, None]
    origin = np.zeros((t.size, 3))
    origin[:, 0] = 0.2 * t
    tips = tips + origin[:, None]
    truth = fingertip_polygon_area(tips)
    tips[50:60, 2] = np.nan
    origin[100:105] = np.nan
    prof = compute_profiles(t, tips, origin)
    assert np.all(np.isfinite(prof.area)) and np.all(np.isfinite(prof.speed))
    assert prof.tips_valid.sum() == t.size - 10 and not prof.tips_valid[50:60].any()
    assert prof.origin_valid.sum() == t.size - 5
    # Area grows quadratically in r: linear interpolation over 0.1 s is within 1e-3 relative.
    np.testing.assert_allclose(prof.area, truth, rtol=1e-3)
    np.testing.assert_allclose(prof.speed, 0.2, rtol=1e-9)
    assert len(prof.warnings) == 2


def test_bad_inputs():
    t = np.arange(0, 1, 0.01)
    with pytest.raises(ProfileError, match="tips_W must have shape"):
        compute_profiles(t, np.zeros((t.size, 4, 3)), None)
    with pytest.raises(ProfileError, match="no frame has all five"):
        compute_profiles(t, np.full((t.size, 5, 3), np.nan), None)
    with pytest.raises(ProfileError, match="uniform"):
        compute_profiles(np.r_[t[:-1], 3.0], pentagon(0.04, t.size), None)
    with pytest.raises(ProfileError, match="origin_W must have shape"):
        compute_profiles(t, pentagon(0.04, t.size), np.zeros((3, 3)))
    with pytest.raises(ConfigError, match="smoothing_s"):  # a bad parameter: ConfigError
        ProfilesConfig(smoothing_s=0.0)
