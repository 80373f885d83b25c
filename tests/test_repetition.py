"""Tests of grasptrace.repetition: spectrogram detection of repetitive area changes."""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np
import pytest

from grasptrace.errors import ConfigError
from grasptrace.repetition import RepetitionConfig, RepetitionError, detect_repetition


def held_area(t, rng, base=12e-4, noise=0.4e-4):
    """Area held on an object: constant plus slow drift plus white noise, m²."""
    drift = 0.6e-4 * np.sin(2 * np.pi * 0.03 * t + rng.uniform(0, 6))
    return base + drift + rng.normal(0, noise, t.size)


PAPER = RepetitionConfig(method="paper")


@pytest.mark.parametrize("method", ["cycles", "paper"])
@pytest.mark.parametrize("freq", [0.3, 0.8, 1.5])
def test_sinusoid_is_found_with_frequency_and_cycles(freq, method):
    rng = np.random.default_rng(int(freq * 10))
    t = np.arange(0, 40, 0.01)
    s0, s1 = 8.0, 28.0
    inside = (t >= s0) & (t <= s1)
    env = 1.0 + 0.3 * np.sin(2 * np.pi * 0.07 * t)  # amplitude varies by +-30 %
    area = held_area(t, rng) + np.where(inside, 2e-4 * env * np.sin(2 * np.pi * freq * (t - s0)), 0)
    rep = detect_repetition(t, area, [(2.0, 36.0)], RepetitionConfig(method=method))
    assert len(rep.intervals) == 1
    iv = rep.intervals[0]
    assert iv.phase_index == 0
    assert iv.frequency_hz == pytest.approx(freq, rel=0.05)
    assert abs(iv.cycles - freq * (s1 - s0)) <= 1.0
    assert abs(iv.start - s0) < 1.0 and abs(iv.end - s1) < 1.0
    if method == "paper":
        assert iv.cycles == pytest.approx(iv.frequency_hz * (iv.end - iv.start))
        assert iv.evidence.startswith("spectrogram") and iv.autocorrelation is None
    else:
        # Counted on the signal (a whole number), and the frequency within 1 %.
        assert iv.cycles == int(iv.cycles)
        assert iv.frequency_hz == pytest.approx(freq, rel=0.01)
        assert "cycles" in iv.evidence and "autocorrelation of the area" in iv.evidence
        assert iv.autocorrelation > 0.8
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


@pytest.mark.parametrize("method", ["cycles", "paper"])
def test_noise_only_reports_none(method):
    rng = np.random.default_rng(7)
    t = np.arange(0, 60, 0.01)
    for _ in range(3):
        rep = detect_repetition(
            t, held_area(t, rng), [(0.0, 60.0)], RepetitionConfig(method=method)
        )
        assert rep.intervals == ()


@pytest.mark.parametrize("method", ["cycles", "paper"])
def test_single_open_close_reports_none(method):
    # A long manipulation with one smooth regrip (open then close) and a slow squeeze.
    rng = np.random.default_rng(8)
    t = np.arange(0, 50, 0.01)
    bump = 4e-4 * np.exp(-0.5 * ((t - 20) / 0.8) ** 2)
    step = 3e-4 / (1 + np.exp(-(t - 35) / 0.5))
    cfg = RepetitionConfig(method=method)
    rep = detect_repetition(t, held_area(t, rng) + bump + step, [(0.0, 50.0)], cfg)
    assert rep.intervals == ()


@pytest.mark.parametrize("method", ["cycles", "paper"])
def test_grasp_release_profile_reports_none(method):
    # Whole task: open approach, close on the object, long hold, open at release.
    rng = np.random.default_rng(9)
    t = np.arange(0, 40, 0.01)
    a = np.interp(t, [0, 1.0, 2.0, 2.6, 33.0, 33.6, 40], [20, 20, 40, 12, 12, 36, 30]) * 1e-4
    area = a + rng.normal(0, 0.4e-4, t.size)
    rep = detect_repetition(t, area, [(2.6, 33.0)], RepetitionConfig(method=method))
    assert rep.intervals == ()


@pytest.mark.parametrize("method", ["cycles", "paper"])
def test_too_few_cycles_in_phase_is_not_repetition(method):
    cfg = RepetitionConfig(method=method)
    t = np.arange(0, 20, 0.02)
    area = 1.0 + 0.3 * np.sin(2 * np.pi * 0.25 * t)
    if method == "paper":
        # 0.25 Hz over a 10 s phase is 2.5 cycles < P_min = 3 (F_min = 0.3 Hz).
        assert detect_repetition(t, area, [(5.0, 15.0)], cfg).intervals == ()
    else:
        # Counted on the signal: 5.5-13.5 s holds two peaks (9, 13 s) and two troughs.
        assert detect_repetition(t, area, [(5.5, 13.5)], cfg).intervals == ()
        # 5-15 s holds three peaks (5, 9, 13 s) and three troughs: "at least three peaks".
        (iv,) = detect_repetition(t, area, [(5.0, 15.0)], cfg).intervals
        assert iv.cycles == 3
    # ... while the same signal over the whole 20 s (5 cycles) is.
    assert len(detect_repetition(t, area, [(0.0, 20.0)], cfg).intervals) == 1


def test_short_phase_is_skipped_with_warning_by_the_paper_rule():
    t = np.arange(0, 20, 0.01)
    area = 1.0 + 0.3 * np.sin(2 * np.pi * 1.0 * t)
    rep = detect_repetition(t, area, [(2.0, 5.0)], PAPER)  # 3 s < min_window_s = 4 s
    assert rep.intervals == () and rep.times.size == 0
    assert any("shorter than the shortest" in w for w in rep.warnings)


def test_phase_shorter_than_the_window_uses_a_phase_long_window():
    # A 6 s screwing phase (shorter than the 9.5 s window) is analysed with a 6 s window.
    t = np.arange(0, 20, 0.01)
    inside = (t >= 2.0) & (t <= 8.0)
    area = 1.0 + np.where(inside, 0.3 * np.sin(2 * np.pi * 1.0 * (t - 2.0)), 0.0)
    rep = detect_repetition(t, area, [(2.0, 8.0)], PAPER)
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
    cfg = RepetitionConfig(method="paper", refine_edges=False)
    a = detect_repetition(t, area, [(0.0, 12.0)], dataclasses.replace(cfg, batch=1))
    b = detect_repetition(t, area, [(0.0, 12.0)], dataclasses.replace(cfg, batch=7))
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
    with pytest.raises(ConfigError, match="detrend"):  # a bad parameter: ConfigError
        RepetitionConfig(detrend="cubic")
    bad = np.ones(t.size)
    bad[0] = np.inf
    with pytest.raises(RepetitionError, match="finite"):
        detect_repetition(t, bad, [])
    with pytest.raises(ConfigError, match="method"):
        RepetitionConfig(method="wavelet")
    with pytest.raises(RepetitionError, match="roll must have shape"):
        detect_repetition(t, np.ones(t.size), [], roll=np.ones(4))
    with pytest.raises(RepetitionError, match="roll must be finite"):
        detect_repetition(t, np.ones(t.size), [], roll=bad)


# ---- method "cycles" in short phases (issue 19)


def pulse_train(t, t0, freq, n_strokes, *, pauses=(), jitter=None, amp=4e-4):
    """Area of a hand turning a cap: closed while twisting, open while returning, m².

    Each stroke period starts closed (area low) and opens at 0.5 of the period until 0.88;
    ``pauses`` (s) are added, open, after the strokes of those indices. The last stroke ends
    the phase closed. Returns (area offset (n,), end time, mean period).
    """
    periods = np.full(n_strokes, 1.0 / freq) if jitter is None else np.asarray(jitter) / freq
    pause = np.zeros(n_strokes)
    for k, q in pauses:
        pause[k] = q
    out = np.zeros_like(t)
    start = t0
    for k in range(n_strokes):  # a few strokes: a test helper, not a hot path
        p = periods[k]
        if k < n_strokes - 1:
            o0, o1 = start + 0.5 * p, start + 0.88 * p + pause[k]
            edge = 0.06 * p
            rise = np.clip((t - o0) / edge, 0, 1)
            fall = np.clip((o1 + edge - t) / edge, 0, 1)
            out += amp * np.minimum(rise, fall) * ((t >= o0) & (t <= o1 + edge))
        start += p + pause[k]
    return out, start - 0.5 * periods[-1], float(np.mean(periods))


@pytest.mark.parametrize(
    ("freq", "cycles", "phase"),
    [(1.35, 7, 8.2), (1.2, 6, 7.4), (2.0, 4, 3.0), (0.7, 4, 7.0)],
)
def test_sinusoid_in_a_short_phase_is_found_with_its_frequency_and_cycles(freq, cycles, phase):
    # The clean misses: 7 twists at 1.35 Hz over 5.2 s in an 8.2 s phase, 6 at 1.2 Hz
    # over 5.0 s in a 7.4 s phase; and shorter, faster or slower ones.
    rng = np.random.default_rng(cycles)
    t = np.arange(0, 30, 0.01)
    a0 = 10.0
    s0 = a0 + 0.5 * (phase - cycles / freq)  # the oscillation centred in the phase
    on = (t >= s0) & (t <= s0 + cycles / freq)
    area = held_area(t, rng) + np.where(on, 2e-4 * np.sin(2 * np.pi * freq * (t - s0)), 0.0)
    rep = detect_repetition(t, area, [(a0, a0 + phase)])
    (iv,) = rep.intervals
    assert iv.frequency_hz == pytest.approx(freq, rel=0.03)
    assert abs(iv.cycles - cycles) <= 1
    assert iv.start >= a0 and iv.end <= a0 + phase
    assert abs(iv.start - s0) < 0.5 / freq and abs(iv.end - (s0 + cycles / freq)) < 0.5 / freq
    assert "windows of 3 cycles" in iv.evidence and iv.window_s == pytest.approx(3 / freq, 0.1)
    # The frequency resolution is stated against the phase length.
    assert any(f"1 / {phase:.2f} s" in w for w in rep.warnings)


def test_twists_with_a_regrip_pause_are_counted_on_the_signal():
    # 6 strokes at 1.4 Hz (period s.d. 8 %), a 0.9 s regrip pause after the second, starting
    # 0.1 s after the grasp: the cycles are the strokes, the frequency that of the strokes.
    rng = np.random.default_rng(5)
    t = np.arange(0, 20, 0.01)
    jitter = np.array([1.05, 0.93, 1.08, 0.97, 1.02, 0.95])
    pulses, end, period = pulse_train(t, 5.1, 1.4, 6, pauses=[(1, 0.9)], jitter=jitter)
    grasp = 12e-4 + 8e-4 * ((t < 4.8) | (t > end + 0.2))  # open before the grasp, after release
    area = held_area(t, rng, base=0.0) + grasp + pulses
    rep = detect_repetition(t, area, [(5.0, end)])
    (iv,) = rep.intervals
    assert iv.cycles == 6
    assert iv.frequency_hz == pytest.approx(1.0 / period, rel=0.03)
    # Counted from the signal, not frequency x duration (the pause would add a cycle).
    assert abs(iv.cycles - iv.frequency_hz * (iv.end - iv.start)) > 0.5


@pytest.mark.parametrize("phase", [3.0, 5.0, 8.0])
def test_noise_or_a_single_bump_in_a_short_phase_is_not_repetition(phase):
    rng = np.random.default_rng(int(10 * phase))
    t = np.arange(0, 30, 0.01)
    a0 = 10.0
    for _ in range(5):
        assert detect_repetition(t, held_area(t, rng), [(a0, a0 + phase)]).intervals == ()
    # One regrip (open and close) in the middle of the phase, with tremor-like jitter.
    mid = a0 + 0.5 * phase
    bump = 4e-4 * np.exp(-0.5 * ((t - mid) / 0.25) ** 2)
    jitter = 0.3e-4 * np.sin(2 * np.pi * 9.0 * t)
    area = held_area(t, rng) + bump + jitter
    assert detect_repetition(t, area, [(a0, a0 + phase)]).intervals == ()
    # Two twists are a turn, not a repetition (fewer than P_min = 3 cycles).
    pulses, end, _ = pulse_train(t, a0 + 0.2, 2.0 / (phase - 0.5), 2)
    rep = detect_repetition(t, held_area(t, rng) + pulses, [(a0, a0 + phase)])
    assert rep.intervals == ()


def test_wrist_roll_is_a_further_independent_estimate():
    rng = np.random.default_rng(3)
    t = np.arange(0, 20, 0.01)
    on = (t >= 6.0) & (t <= 11.0)
    area = held_area(t, rng) + np.where(on, 2e-4 * np.sin(2 * np.pi * 1.2 * (t - 6.0)), 0.0)
    roll = np.where(on, 0.3 * np.sin(2 * np.pi * 1.2 * (t - 6.0) + 0.5), 0.0)
    roll = roll + rng.normal(0, 0.01, t.size)
    (iv,) = detect_repetition(t, area, [(5.5, 11.5)], roll=roll).intervals
    assert "autocorrelation of the roll" in iv.evidence
    assert iv.frequency_hz == pytest.approx(1.2, rel=0.03) and abs(iv.cycles - 6) <= 1
    # A roll that does not oscillate adds nothing, and takes nothing away.
    (iv2,) = detect_repetition(t, area, [(5.5, 11.5)], roll=np.zeros(t.size)).intervals
    assert "roll" not in iv2.evidence and iv2.cycles == iv.cycles


def test_a_simulated_screw_task_end_to_end(tmp_path):
    # A fast, short screw task with a regrip pause, through the whole pipeline into task.json.
    from grasptrace.io import load_recording
    from grasptrace.pipeline import analyze
    from grasptrace.schema import validate_task
    from grasptrace.simulate import simulate
    from grasptrace.task import task_document

    out = simulate(
        "paper-screw",
        tmp_path / "screw",
        seed=2000013,  # a tuning seed (issue 19): 6 strokes at 1.41 Hz with a 1 s pause
        image_width=160,
        image_height=120,
        screw_hz=(0.3, 2.0),
        screw_cycles=(3, 10),
        screw_lead_s=(0.0, 1.0),
        screw_pause_probability=0.3,
        screw_period_jitter=0.08,
    )
    truth = json.loads((pathlib.Path(out) / "truth.json").read_text())["subtasks"][0]
    tr = truth["repetitive"]
    assert tr["cycles"] == 6 and tr["pauses_s"]
    an = analyze(load_recording(out))
    (st,) = an.subtasks
    (found,) = st.repetitive
    assert found.frequency_hz == pytest.approx(tr["frequency_hz"], rel=0.03)
    assert abs(found.cycles - tr["cycles"]) <= 1
    assert "cycles" in found.evidence
    doc = task_document(an)
    validate_task(doc)
    assert doc["subtasks"][0]["repetitive"][0]["evidence"] == found.evidence
    # The paper's rule alone misses this 4.9 s phase of fast twists (issue 19).
    paper = detect_repetition(an.profiles.t, an.profiles.area, [st.phases["manipulation"]], PAPER)
    assert paper.intervals == ()


@pytest.mark.parametrize("fs", [2.0, 10.0, 30.0])
def test_white_noise_at_low_sample_rates_is_not_repetition(fs):
    # Few samples per cycle make noise look periodic: the cycles need several samples each.
    t = np.arange(0, 60, 1 / fs)
    for seed in range(4):
        area = np.random.default_rng(seed).normal(size=t.size)
        for phases in ([(0.0, 60.0)], [(10.0, 12.0), (20.0, 50.0)], [(5.0, 9.0), (30.0, 36.0)]):
            assert detect_repetition(t, area, phases).intervals == ()
    # ... while a sinusoid of 8 samples per cycle at 10 Hz still is.
    if fs == 10.0:
        area = 1.0 + 0.2 * np.sin(2 * np.pi * 1.25 * t)
        (iv,) = detect_repetition(t, area, [(20.0, 26.0)]).intervals
        assert iv.frequency_hz == pytest.approx(1.25, rel=0.03) and abs(iv.cycles - 7.5) <= 1


# ---- the cycles' extremes: held levels at the ends, wobbles, noise (issue 19, session 5)


def grasped_twists(t, rng, *, s0, freq, n_cycles, hold_s=1.8, noise=1e-4):
    """Area of a grip that closes on an object, holds, twists and is released, m².

    The aperture closes from 0.9 to 0.3 at ``s0 - hold_s``, oscillates by +-0.12 about 0.3
    from ``s0`` for ``n_cycles`` cycles (sin: up first), holds, and opens at the end; the
    area grows with the square of the aperture, so the held grip sits below the twists'
    mid level (by a quarter of their half swing) and above their troughs. Returns the area
    and the (start, end) of the manipulation phase.
    """
    s1 = s0 + n_cycles / freq
    g, r = s0 - hold_s, s1 + 0.4
    ap = np.interp(t, [0.0, g - 0.4, g, r, r + 0.4, t[-1]], [0.9, 0.9, 0.3, 0.3, 0.9, 0.9])
    on = (t >= s0) & (t <= s1)
    ap = ap + np.where(on, 0.12 * np.sin(2 * np.pi * freq * (t - s0)), 0.0)
    return 1e-2 * ap**2 + rng.normal(0.0, noise, t.size), (g, r)


@pytest.mark.parametrize(("freq", "n_cycles"), [(0.46, 5), (0.6, 5), (1.4, 15)])
def test_a_held_grip_before_the_twists_is_not_a_cycle(freq, n_cycles):
    # The grip held between the grasp and the first twist is an extreme of the smoothed area
    # (the closure is higher, the first twist too), half a swing from the twists' extremes:
    # it must neither add a cycle nor start the interval a cycle early.
    t = np.arange(0, 40, 0.01)
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        s0 = 10.0
        area, phase = grasped_twists(t, rng, s0=s0, freq=freq, n_cycles=n_cycles)
        (iv,) = detect_repetition(t, area, [phase]).intervals
        assert iv.cycles == n_cycles  # n peaks and n troughs: the held grip is not one
        assert abs(iv.start - s0) < 0.15 / freq
        assert abs(iv.end - (s0 + n_cycles / freq)) < 0.3 / freq
        assert iv.frequency_hz == pytest.approx(freq, rel=0.02)


def test_noise_of_a_still_hold_between_grasp_and_release_is_not_repetition():
    # A short hold (1.6-2.2 s) between the grasp's closure and the release's opening: the
    # smoothed sensor noise has peaks and troughs at a few Hz, but they swing about one noise
    # s.d., a twist many.
    t = np.arange(0, 12, 0.01)
    # Of 2000 such holds (seeds 200-2199) the rule without the noise comparison reported 14,
    # these (0.7 %, as on bench_segmentation's Monte-Carlo: 2 holds in about 440).
    for seed in (131, 303, 348, 382, 569, 716, 737, 791, 1160, 1220, 1475, 1497, 1843, 1988):
        rng = np.random.default_rng(200 + seed)
        g = 4.0
        r = g + rng.uniform(1.6, 2.2)
        ap = np.interp(t, [0.0, g - 0.4, g, r, r + 0.5, 12.0], [0.9, 0.9, 0.3, 0.3, 0.9, 0.9])
        area = 1e-2 * ap**2 + rng.normal(0.0, 1e-4, t.size)
        rep = detect_repetition(t, area, [(g, r)])
        assert rep.intervals == (), (seed, rep.intervals)
    # ... while twists of one noise s.d. times 10 in the same hold are found.
    on = (t >= g + 0.2) & (t <= g + 0.2 + 4 / 2.5)
    twist = np.where(on, 1e-3 * np.sin(2 * np.pi * 2.5 * (t - g - 0.2)), 0.0)
    (iv,) = detect_repetition(t, area + twist, [(g, r)]).intervals
    assert iv.cycles == 4


def test_a_wobble_of_the_open_hand_in_a_regrip_pause_is_not_a_cycle():
    # 6 strokes at 1.2 Hz; during a 1 s regrip pause (hand open) the hand closes a little and
    # opens again (0.4 of a swing): one open level, not a further cycle.
    rng = np.random.default_rng(11)
    t = np.arange(0, 20, 0.01)
    pulses, end, period = pulse_train(t, 5.1, 1.2, 6, pauses=[(2, 1.0)])
    # The pause follows stroke 2's opening: the open plateau spans about 7.2-8.4 s.
    k = 5.1 + 2 * period + 0.88 * period + 0.5
    dip = 0.4 * 4e-4 * np.exp(-0.5 * ((t - k) / 0.12) ** 2)
    grasp = 12e-4 + 8e-4 * ((t < 4.8) | (t > end + 0.2))
    area = held_area(t, rng, base=0.0) + grasp + pulses - dip
    (iv,) = detect_repetition(t, area, [(5.0, end)]).intervals
    assert iv.cycles == 6
    assert iv.frequency_hz == pytest.approx(1.0 / period, rel=0.03)


def test_twists_with_two_regrip_pauses_agree_with_the_spectrum_that_sees_the_pauses():
    # 5 strokes at 1.2 Hz with regrip pauses of 0.9 s and 0.6 s after the second and third:
    # the windows of three cycles span the pauses, so the spectral frequency lies near the
    # rate with the pauses, while the crossings' rate leaves them out; both describe the same
    # twists (compared only without the pauses, the two disagreed and nothing was reported).
    t = np.arange(0, 20, 0.01)
    pulses, end, period = pulse_train(t, 5.1, 1.2, 5, pauses=[(1, 0.9), (2, 0.6)])
    grasp = 12e-4 + 8e-4 * ((t < 4.8) | (t > end + 0.2))
    for seed in (12, 13):
        area = held_area(t, np.random.default_rng(seed), base=0.0) + grasp + pulses
        rep = detect_repetition(t, area, [(5.0, end)])
        (iv,) = rep.intervals
        assert iv.cycles == 5
        assert iv.frequency_hz == pytest.approx(1.0 / period, rel=0.03)
        assert "with the pauses" not in " ".join(rep.warnings)
