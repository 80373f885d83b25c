"""Tests of the glove and tracker sensor models."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.errors import GrasptraceError
from grasptrace.simulate.sensors import (
    DEFAULT_GLOVE_GAIN_DEG,
    DEFAULT_GLOVE_OFFSET,
    hold_bias,
    metal_bias,
    penetrating_rotvec,
    sample_glove,
    sample_times,
    sample_tracker,
)
from grasptrace.transforms import make_transform

T_TRUE = np.arange(0, 60.0 * 240 + 1) / 240.0  # 60 s at 240 Hz


def constant_glove(value_rad=0.5, k=18):
    return np.full((len(T_TRUE), k), value_rad)


def test_sample_times_rate_offset_and_order():
    t, t_meas = sample_times(T_TRUE, 90.0, start_offset_s=0.3, jitter_fraction=0.05, rng=0)
    assert np.all(np.diff(t) > 0)
    assert np.median(np.diff(t)) == pytest.approx(1 / 90, rel=0.01)
    assert len(t) == pytest.approx((60.0 - 0.3) * 90, abs=2)
    assert t[0] == pytest.approx(0.3, abs=0.45 / 90)
    assert np.std(np.diff(t)) == pytest.approx(np.sqrt(2) * 0.05 / 90, rel=0.1)
    assert np.array_equal(t, t_meas)
    t, t_meas = sample_times(T_TRUE, 60.0, latency_s=0.02, rng=0)
    np.testing.assert_allclose(t - t_meas, 0.02)
    assert t_meas[0] >= 0 and t_meas[-1] <= T_TRUE[-1]


def test_glove_noise_statistics_without_quantization():
    s = sample_glove(
        T_TRUE,
        constant_glove(),
        rate_hz=100,
        noise_deg=2.0,
        calibration_offset_deg=0.0,
        adc_bits=None,
        rng=1,
    )
    assert s.sensors == 18 and s.units == "deg" and s.values.shape == (len(s.t), 18)
    err = s.values - np.degrees(0.5)
    np.testing.assert_allclose(np.std(err, axis=0), 2.0, rtol=0.04)  # 6000 samples per sensor
    np.testing.assert_allclose(np.mean(err, axis=0), 0.0, atol=4 * 2.0 / np.sqrt(len(s.t)))


def test_glove_calibration_offsets_and_adc_quantization():
    s = sample_glove(
        T_TRUE,
        constant_glove(0.3, k=22),
        rate_hz=60,
        noise_deg=1.0,
        calibration_offset_deg=1.0,
        rng=2,
    )
    err = s.values - np.degrees(0.3)
    bias = np.mean(err, axis=0)
    # one fixed offset per sensor, std 1 deg: bounded, not all alike, not zero
    assert np.all(np.abs(bias) < 4.0) and np.std(bias) > 0.4
    # total std: noise and the ADC step (uniform quantization, gain^2 / 12)
    expected = np.sqrt(1.0 + DEFAULT_GLOVE_GAIN_DEG**2 / 12)
    np.testing.assert_allclose(np.std(err, axis=0), expected, rtol=0.06)
    counts = s.values / DEFAULT_GLOVE_GAIN_DEG + DEFAULT_GLOVE_OFFSET
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-9)  # on the ADC grid


def test_glove_raw_units_and_saturation():
    truth = constant_glove(np.radians(200.0))  # beyond the 8-bit range
    truth[:, 1] = np.radians(30.0)
    s = sample_glove(
        T_TRUE[:2400], truth[:2400], noise_deg=0.0, calibration_offset_deg=0.0, units="raw", rng=3
    )
    assert s.units == "raw"
    np.testing.assert_allclose(s.gain, DEFAULT_GLOVE_GAIN_DEG)
    np.testing.assert_allclose(s.offset, DEFAULT_GLOVE_OFFSET)
    assert np.all(s.values[:, 0] == 255)  # saturated
    assert np.all(s.values[:, 1] == np.rint(30.0 / DEFAULT_GLOVE_GAIN_DEG + DEFAULT_GLOVE_OFFSET))
    assert np.all((s.values >= 0) & (s.values <= 255) & (s.values == np.rint(s.values)))


def test_glove_interpolates_truth_at_its_own_instants():
    truth = np.radians(10.0 + 5.0 * T_TRUE)[:, None] * np.linspace(0.5, 1.5, 18)
    s = sample_glove(
        T_TRUE,
        truth,
        rate_hz=97.0,
        noise_deg=0.0,
        calibration_offset_deg=0.0,
        adc_bits=None,
        start_offset_s=0.123,
        latency_s=0.01,
        rng=4,
    )
    expected = (10.0 + 5.0 * (s.t - 0.01))[:, None] * np.linspace(0.5, 1.5, 18)
    np.testing.assert_allclose(s.values, expected, atol=1e-9)
    r = sample_glove(
        T_TRUE,
        truth,
        rate_hz=97.0,
        noise_deg=0.0,
        calibration_offset_deg=0.0,
        adc_bits=None,
        start_offset_s=0.123,
        latency_s=0.01,
        rng=4,
        units="rad",
    )
    np.testing.assert_allclose(r.values, np.radians(s.values), atol=1e-12)


def test_glove_drop_fraction_and_determinism():
    full = sample_glove(T_TRUE, constant_glove(), rate_hz=120, rng=5)
    dropped = sample_glove(T_TRUE, constant_glove(), rate_hz=120, drop_fraction=0.1, rng=5)
    assert len(dropped.t) == len(full.t) - round(0.1 * len(full.t))
    again = sample_glove(T_TRUE, constant_glove(), rate_hz=120, drop_fraction=0.1, rng=5)
    assert np.array_equal(dropped.t, again.t) and np.array_equal(dropped.values, again.values)
    other = sample_glove(T_TRUE, constant_glove(), rate_hz=120, drop_fraction=0.1, rng=6)
    assert not np.array_equal(dropped.values, other.values)


def test_glove_rejects_bad_truth():
    with pytest.raises(GrasptraceError, match=r"\(n, 18\) or \(n, 22\)"):
        sample_glove(T_TRUE, np.zeros((len(T_TRUE), 20)))
    bad = constant_glove()
    bad[5, 3] = np.nan
    with pytest.raises(GrasptraceError, match="finite"):
        sample_glove(T_TRUE, bad)


def spinning_poses(t):
    """Sensor poses turning about z at 20 deg/s while moving along x at 0.1 m/s."""
    R = Rotation.from_euler(
        "ZYX", np.column_stack([20.0 * t - 170.0, 0 * t + 10.0, 0 * t - 5.0]), degrees=True
    ).as_matrix()
    p = np.column_stack([0.1 * t, 0 * t + 0.2, 0 * t + 0.3])
    return make_transform(R, p)


def test_tracker_exact_without_noise_aer_and_units():
    T = spinning_poses(T_TRUE)
    s = sample_tracker(
        T_TRUE[:2400], T[:2400], rate_hz=60, position_noise_m=0.0, orientation_noise_deg=0.0, rng=7
    )
    assert s.position_units == "cm" and s.orientation == "azimuth-elevation-roll"
    np.testing.assert_allclose(s.position[:, 0], 100 * 0.1 * s.t, atol=1e-9)
    np.testing.assert_allclose(s.position[:, 1:], [[20.0, 30.0]] * len(s.t), atol=1e-9)
    az = (20.0 * s.t - 170.0 + 180.0) % 360.0 - 180.0  # slerp of a constant-rate spin is exact
    np.testing.assert_allclose(s.orientation_values[:, 0], az, atol=1e-7)
    np.testing.assert_allclose(s.orientation_values[:, 1:], [[10.0, -5.0]] * len(s.t), atol=1e-7)
    # AER round trip: the angles rebuild the interpolated rotations
    R_back = Rotation.from_euler("ZYX", s.orientation_values, degrees=True).as_matrix()
    R_true = Rotation.from_euler(
        "ZYX", np.column_stack([az, 0 * az + 10, 0 * az - 5]), degrees=True
    ).as_matrix()
    np.testing.assert_allclose(R_back, R_true, atol=1e-9)


def test_tracker_noise_statistics_and_quaternions():
    T = spinning_poses(T_TRUE)
    kw = dict(rate_hz=120, position_noise_m=0.001, orientation_noise_deg=0.4, rng=8)
    s = sample_tracker(T_TRUE, T, position_units="m", **kw)
    q = sample_tracker(T_TRUE, T, position_units="mm", orientation="quaternion-wxyz", **kw)
    t_meas = s.t
    p_true = np.column_stack([0.1 * t_meas, 0 * t_meas + 0.2, 0 * t_meas + 0.3])
    np.testing.assert_allclose(np.std(s.position - p_true, axis=0), 0.001, rtol=0.03)
    R_true = Rotation.from_matrix(spinning_poses(t_meas)[:, :3, :3])
    R_meas = Rotation.from_euler("ZYX", s.orientation_values, degrees=True)
    rotvec = np.degrees((R_meas * R_true.inv()).as_rotvec())
    np.testing.assert_allclose(np.std(rotvec, axis=0), 0.4, rtol=0.03)
    np.testing.assert_allclose(np.mean(rotvec, axis=0), 0.0, atol=0.02)
    # the quaternion stream is the same measurement
    np.testing.assert_allclose(q.position, 1000 * s.position, atol=1e-9)
    R_q = Rotation.from_quat(q.orientation_values[:, [1, 2, 3, 0]])
    assert np.max((R_q * R_meas.inv()).magnitude()) < 1e-9
    assert np.all(np.einsum("ij,ij->i", q.orientation_values[1:], q.orientation_values[:-1]) > 0)


def test_tracker_drops_rates_and_calibration_pass_through():
    T = spinning_poses(T_TRUE)
    T_ws = make_transform(np.eye(3), [0.5, 0.0, 0.1])
    s = sample_tracker(
        T_TRUE, T, rate_hz=30, drop_fraction=0.05, start_offset_s=1.0, rng=9, T_world_source=T_ws
    )
    n_full = int(np.floor(59.0 * 30)) + 1
    assert len(s.t) in (n_full - round(0.05 * n_full), n_full - 1 - round(0.05 * (n_full - 1)))
    assert np.median(np.diff(s.t)) == pytest.approx(1 / 30, rel=0.01)
    assert np.array_equal(s.T_world_source, T_ws) and np.array_equal(s.T_sensor_hand, np.eye(4))


def test_tracker_applies_the_bias_exactly():
    T = spinning_poses(T_TRUE[:2400])
    bias = np.column_stack(
        [
            np.radians(3.0) * np.sin(T_TRUE[:2400]),
            0 * T_TRUE[:2400],
            0 * T_TRUE[:2400] + np.radians(1.0),
        ]
    )
    s = sample_tracker(
        T_TRUE[:2400], T, position_noise_m=0.0, orientation_noise_deg=0.0, bias=bias, rng=10
    )
    R_meas = Rotation.from_euler("ZYX", s.orientation_values, degrees=True)
    R_true = Rotation.from_matrix(spinning_poses(s.t)[:, :3, :3])
    got = (R_meas * R_true.inv()).as_rotvec()
    # linear interpolation of the bias between 240 Hz samples: error ~ 3 deg * (dt^2 / 8)
    expected = np.column_stack([np.radians(3.0) * np.sin(s.t), 0 * s.t, 0 * s.t + np.radians(1)])
    np.testing.assert_allclose(got, expected, atol=1e-6)
    calls = []

    def fn(t, T_ss):
        calls.append(len(t))
        return np.tile([0.0, np.radians(2.0), 0.0], (len(t), 1))

    c = sample_tracker(
        T_TRUE[:2400], T, position_noise_m=0.0, orientation_noise_deg=0.0, bias=fn, rng=10
    )
    R_c = Rotation.from_euler("ZYX", c.orientation_values, degrees=True)
    got = np.degrees((R_c * R_true.inv()).as_rotvec())
    np.testing.assert_allclose(got, [[0.0, 2.0, 0.0]] * len(c.t), atol=1e-7)
    assert calls == [len(c.t)]


def test_metal_bias_bounded_grows_near_metal_and_is_smooth():
    # the sensor passes straight through a metal centre at x = 0
    t = np.arange(0, 10.0, 1 / 240)
    p = np.column_stack([0.1 * (t - 5.0), 0 * t, 0 * t])
    b = metal_bias(p, np.array([[0.0, 0.0, 0.0]]), max_deg=4.0, radius_m=0.15, rng=11)
    mag = np.degrees(np.linalg.norm(b, axis=1))
    assert np.all(mag <= 4.0 + 1e-12)
    assert mag[np.argmin(np.abs(t - 5.0))] == pytest.approx(4.0)
    at_radius = np.argmin(np.abs(np.abs(p[:, 0]) - 0.15))
    assert mag[at_radius] == pytest.approx(2.0, rel=0.01)
    assert mag[0] < 4.0 / (1 + (0.5 / 0.15) ** 3) + 1e-9  # far away: small
    step = np.degrees(np.linalg.norm(np.diff(b, axis=0), axis=1))
    assert np.max(step) < 0.01  # deg per 1/240 s: smooth, no jumps
    # determinism per seed; a different seed gives a different axis
    assert np.array_equal(b, metal_bias(p, np.zeros((1, 3)), 4.0, 0.15, rng=11))
    assert not np.allclose(b, metal_bias(p, np.zeros((1, 3)), 4.0, 0.15, rng=12))


def test_metal_bias_drift_moving_metal_and_overlap_bound():
    t = np.arange(0, 60.0, 1 / 60)
    p = np.zeros((len(t), 3))
    b = metal_bias(
        p,
        np.zeros((1, 3)),
        max_deg=5.0,
        radius_m=0.1,
        rng=13,
        t=t,
        drift_deg=20.0,
        drift_period_s=30.0,
    )
    mag = np.degrees(np.linalg.norm(b, axis=1))
    np.testing.assert_allclose(mag, 5.0, atol=1e-9)  # drift turns the axis, keeps the size
    axis = b / np.linalg.norm(b, axis=1, keepdims=True)
    swing = np.degrees(np.arccos(np.clip(axis @ axis[0], -1, 1)))
    assert 5.0 < np.max(swing) <= 40.0 + 1e-9  # it wanders, by at most twice the amplitude
    assert np.max(np.degrees(np.arccos(np.clip(np.sum(axis[1:] * axis[:-1], 1), -1, 1)))) < 0.1
    # a metal object carried along with the sensor: full bias all the time
    moving = metal_bias(p + [[0.3, 0, 0]], (p + [[0.3, 0, 0]])[:, None, :], 5.0, 0.1, rng=13)
    np.testing.assert_allclose(np.degrees(np.linalg.norm(moving, axis=1)), 5.0)
    # many coincident centres do not add beyond the bound
    many = metal_bias(p[:10], np.zeros((6, 3)), 5.0, 0.1, rng=14)
    assert np.all(np.degrees(np.linalg.norm(many, axis=1)) <= 5.0 + 1e-9)


def test_hold_bias_is_the_error_over_each_grasp_faded_in_and_out():
    t = np.linspace(0.0, 10.0, 1001)
    v = np.array([[0.1, 0.0, 0.0], [0.0, -0.05, 0.02]])
    b = hold_bias(t, np.array([[2.0, 4.0], [7.0, 8.0]]), v, ramp_s=0.5)
    np.testing.assert_allclose(b[(t >= 2.0) & (t <= 4.0)], np.tile(v[0], (201, 1)), atol=1e-12)
    np.testing.assert_allclose(b[(t >= 7.0) & (t <= 8.0)], np.tile(v[1], (101, 1)), atol=1e-12)
    assert np.all(b[(t <= 1.5) | ((t >= 4.5) & (t <= 6.5)) | (t >= 8.5)] == 0.0)
    # halfway up the ramp: smoothstep(0.5) = 0.5
    np.testing.assert_allclose(b[np.searchsorted(t, 1.75)], 0.5 * v[0], atol=1e-12)
    assert np.max(np.abs(np.diff(b, axis=0))) < 0.1 * 0.01 / 0.5 * 1.5 + 1e-12  # smooth
    with pytest.raises(GrasptraceError):
        hold_bias(t, np.array([[2.0, 4.0]]), v)


def test_hold_bias_by_distance_fades_with_the_sensor_s_distance_from_the_grasp():
    t = np.linspace(0.0, 10.0, 1001)
    x = np.where(t < 1.5, 0.1 * (1.5 - t), 0.0)  # arrives at 1.5 s, still until the grasp
    x = np.where(t > 4.0, 0.1 * (t - 4.0), x)  # leaves at the release
    p = np.stack([x, np.zeros_like(t), np.zeros_like(t)], axis=1)
    v = np.array([[0.1, 0.0, 0.0]])
    b = hold_bias(t, np.array([[2.0, 4.0]]), v, positions_W=p, ramp_m=0.08)
    # at the grasp position already before the grasp: the grasp's error
    np.testing.assert_allclose(b[(t >= 1.5) & (t <= 4.0)], np.tile(v[0], (251, 1)), atol=1e-12)
    # 2 cm away: smoothstep(1 - 2/8) = 0.84375, before and after
    for tq in (1.3, 4.2):
        np.testing.assert_allclose(b[np.searchsorted(t, tq)], 0.84375 * v[0], atol=1e-9)
    assert np.all(b[(t <= 0.69) | (t >= 4.81)] == 0.0)  # 8 cm and farther
    with pytest.raises(GrasptraceError):
        hold_bias(t, np.array([[2.0, 4.0]]), v, positions_W=p)


def _hand_touching_a_table():
    from grasptrace.hand import HandModel, segments_from_glove

    _, seg = segments_from_glove(np.zeros((1, 18)), np.eye(4)[None], HandModel())
    palm = seg.palm[0]
    n = np.cross(palm[2] - palm[0], palm[3] - palm[1])
    n /= np.linalg.norm(n)
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    g = np.arange(-0.12, 0.12 + 1e-9, 0.004)
    U, V = np.meshgrid(g, g, indexing="ij")
    base = palm.mean(axis=0) - n * (seg.palm_half_thickness + 0.0005)
    table = base + U.reshape(-1, 1) * u + V.reshape(-1, 1) * w
    return seg, palm.mean(axis=0) + 0.03 * n, table, n


def test_penetrating_rotvec_pushes_the_hand_into_the_object():
    from grasptrace.proximity import segment_surface_distances

    seg, pivot, table, n = _hand_touching_a_table()
    angle = np.radians(7.0)
    rv, depth = penetrating_rotvec(seg, pivot, table, angle, rng=5)
    assert np.linalg.norm(rv) == pytest.approx(angle)
    assert depth > 0.001
    R = Rotation.from_rotvec(rv).as_matrix()
    meas = seg.transformed(make_transform(R, pivot - R @ pivot))
    assert -segment_surface_distances(meas, table)[0].min() == pytest.approx(depth, abs=1e-12)
    # deterministic for a seed, and varied across seeds (axes drawn among the penetrating ones)
    assert np.allclose(penetrating_rotvec(seg, pivot, table, angle, rng=5)[0], rv)
    axes = np.array([penetrating_rotvec(seg, pivot, table, angle, rng=s)[0] for s in range(8)])
    assert np.min(axes @ axes.T / angle**2) < 0.9
    # nothing reaches an impossible depth: the deepest axis is returned
    _, deepest = penetrating_rotvec(seg, pivot, table, angle, min_penetration=1.0, rng=5)
    assert deepest >= depth - 1e-12  # the same 64 axes (same seed), the deepest of them
    with pytest.raises(GrasptraceError):
        penetrating_rotvec(seg, pivot, table, -1.0)
