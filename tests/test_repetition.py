"""Tests of grasptrace.repetition: spectrogram detection of repetitive area changes."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.repetition import RepetitionConfig, RepetitionError, detect_repetition


def held_area(t, rng, base=12e-4, noise=0.4e-4):
    """Area held on an object: constant plus slow drift plus white noise, m²."""
    drift = 0.6e-4 * np.sin(2 * np.pi * 0.03 * t + rng.uniform(0, 6))
    return base + drift + rng.normal(0, noise, t.size)


@pytest.mark.parametrize("freq", [0.3, 0.8, 1.5])
def test_sinusoid_is_found_with_frequency_and_cycles(freq):
    rng = np.random.default_rng(int(freq * 10))
    t = np.arange(0, 40, 0.01)
    s0, s1 = 8.0, 28.0
    inside = (t >= s0) & (t <= s1)
    env = 1.0 + 0.3 * np.sin(2 * np.pi * 0.07 * t)  # amplitude varies by +-30 %
    area = held_area(t, rng) + np.where(inside, 2e-4 * env * np.sin(2 * np.pi * freq * (t - s0)), 0)
    rep = detect_repetition(t, area, [(2.0, 36.0)])
    assert len(rep.intervals) == 1
    iv = rep.intervals[0]
    assert iv.phase_index == 0
    assert iv.frequency_hz == pytest.approx(freq, rel=0.05)
    assert abs(iv.cycles - freq * (s1 - s0)) <= 1.0
    assert abs(iv.start - s0) < 1.0 and abs(iv.end - s1) < 1.0
    assert iv.cycles == pytest.approx(iv.frequency_hz * (iv.end - iv.start))
    # The counting peaks lie on the oscillation's frequency (Fig. 12's marks).
    assert rep.peak_times.size > 0
    assert np.median(rep.peak_freqs) == pytest.approx(freq, rel=0.05)
    assert rep.magnitude.shape == (rep.freqs.size, rep.times.size)
    assert rep.times[0] == pytest.approx(2.0) and rep.freqs[-1] >= 3.0


def test_magnitude_is_amplitude():
    t = np.arange(0, 30, 0.05)
    f = 100 / 95  # 10 cycles per 9.5 s window: on a bin
    rep = detect_repetition(t, 1.0 + 0.25 * np.sin(2 * np.pi * f * t), [(0.0, 30.0)])
    mid = rep.times.size // 2
    assert rep.magnitude[:, mid].max() == pytest.approx(0.25, rel=0.02)


def test_noise_only_reports_none():
    rng = np.random.default_rng(7)
    t = np.arange(0, 60, 0.01)
    for _ in range(3):
        rep = detect_repetition(t, held_area(t, rng), [(0.0, 60.0)])
        assert rep.intervals == ()


def test_single_open_close_reports_none():
    # A long manipulation with one smooth regrip (open then close) and a slow squeeze.
    rng = np.random.default_rng(8)
    t = np.arange(0, 50, 0.01)
    bump = 4e-4 * np.exp(-0.5 * ((t - 20) / 0.8) ** 2)
    step = 3e-4 / (1 + np.exp(-(t - 35) / 0.5))
    rep = detect_repetition(t, held_area(t, rng) + bump + step, [(0.0, 50.0)])
    assert rep.intervals == ()


def test_grasp_release_profile_reports_none():
    # Whole task: open approach, close on the object, long hold, open at release.
    rng = np.random.default_rng(9)
    t = np.arange(0, 40, 0.01)
    a = np.interp(t, [0, 1.0, 2.0, 2.6, 33.0, 33.6, 40], [20, 20, 40, 12, 12, 36, 30]) * 1e-4
    area = a + rng.normal(0, 0.4e-4, t.size)
    rep = detect_repetition(t, area, [(2.6, 33.0)])
    assert rep.intervals == ()


def test_too_few_cycles_in_phase_is_not_repetition():
    # 0.25 Hz over a 10 s phase is 2.5 cycles < P_min = 3 (F_min = 0.3 Hz).
    t = np.arange(0, 20, 0.02)
    area = 1.0 + 0.3 * np.sin(2 * np.pi * 0.25 * t)
    assert detect_repetition(t, area, [(5.0, 15.0)]).intervals == ()
    # ... while the same signal over the whole 20 s (5 cycles) is.
    assert len(detect_repetition(t, area, [(0.0, 20.0)]).intervals) == 1


def test_short_phase_is_skipped_with_warning():
    t = np.arange(0, 20, 0.01)
    area = 1.0 + 0.3 * np.sin(2 * np.pi * 1.0 * t)
    rep = detect_repetition(t, area, [(2.0, 5.0)])  # 3 s < min_window_s = 4 s
    assert rep.intervals == () and rep.times.size == 0
    assert any("shorter than the shortest" in w for w in rep.warnings)


def test_phase_shorter_than_the_window_uses_a_phase_long_window():
    # A 6 s screwing phase (shorter than the 9.5 s window) is analysed with a 6 s window.
    t = np.arange(0, 20, 0.01)
    inside = (t >= 2.0) & (t <= 8.0)
    area = 1.0 + np.where(inside, 0.3 * np.sin(2 * np.pi * 1.0 * (t - 2.0)), 0.0)
    rep = detect_repetition(t, area, [(2.0, 8.0)])
    assert any("analysed with a 6.0" in w and "s window" in w for w in rep.warnings)
    assert len(rep.intervals) == 1
    iv = rep.intervals[0]
    assert abs(iv.frequency_hz - 1.0) < 0.05
    assert abs(iv.cycles - 6.0) <= 1.0
    assert rep.freqs.size == rep.magnitude.shape[0]


def test_batching_gives_the_hop_one_spectrogram():
    rng = np.random.default_rng(3)
    t = np.arange(0, 12, 0.1)
    area = rng.normal(size=t.size)
    a = detect_repetition(t, area, [(0.0, 12.0)], RepetitionConfig(batch=1, refine_edges=False))
    b = detect_repetition(t, area, [(0.0, 12.0)], RepetitionConfig(batch=7, refine_edges=False))
    np.testing.assert_allclose(a.magnitude, b.magnitude, rtol=1e-10, atol=1e-12)
    # One transform per frame; each equals a direct windowed, detrended FFT.
    assert a.times.size == t.size
    from scipy.signal import detrend, get_window

    n_win = 95
    w = get_window("hann", n_win, fftbins=False)
    k = 60
    seg = detrend(area[k - 47 : k + 48])
    direct = 2 * np.abs(np.fft.rfft(seg * w, 2 * n_win)) / w.sum()
    np.testing.assert_allclose(a.magnitude[:, k], direct[: a.freqs.size], rtol=1e-8, atol=1e-12)


def test_bad_input():
    t = np.arange(0, 20, 0.01)
    with pytest.raises(RepetitionError, match="area must have shape"):
        detect_repetition(t, np.ones(3), [])
    with pytest.raises(RepetitionError, match="detrend"):
        RepetitionConfig(detrend="cubic")
    bad = np.ones(t.size)
    bad[0] = np.inf
    with pytest.raises(RepetitionError, match="finite"):
        detect_repetition(t, bad, [])
