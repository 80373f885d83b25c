"""Repetitive motion from the spectrogram of the fingertip area (analysis.md §6).

A short Fourier transform of A(t) is centred at every frame (window ``window_s``, 9.5 s = 19
frames at the paper's 0.5 s frame period; the duration is kept, not the sample count). Within
each manipulation phase, at each frame, the highest spectral peak counts when it exceeds the
frame's average magnitude and its frequency is at least F_min = P_min / M (P_min peaks in a phase
of M frames, i.e. P_min / duration in Hz). Counting frames form the repetitive intervals.

Adaptations to sampling rates far above the paper's 2 Hz [ours, all named in
:class:`RepetitionConfig`]:

- Each window is linearly detrended (``detrend``): the area's slow drift and the grasp/release
  steps would otherwise dominate the low bins.
- The spectrum is considered, and averaged, only up to ``max_frequency_hz`` (the paper's
  Nyquist was 1 Hz). At 100 Hz the bins up to 50 Hz hold only sensor noise, and their average
  would make any peak "exceed the average".
- A peak must be a local maximum of the magnitude (its neighbours, the ignored low bins
  included, are lower): the leakage of a step, falling like 1/f from the DC bin, then never
  counts, while a sinusoid's peak does.
- It must exceed ``peak_to_mean_ratio`` times the average (the paper: 1). The maximum of ~25
  noise bins exceeds their mean almost always; a ratio of 3 makes that rare.
- The interval's ends are refined on the envelope of the area band-passed around the dominant
  frequency (``refine_edges``): a 9.5 s window sees an oscillation well before its first cycle,
  which would add up to half a window (several cycles) to each end.

All transforms are computed with :class:`scipy.signal.ShortTimeFFT`; to avoid its per-slice
Python loop at hop 1, the signal is stacked as ``batch`` shifted copies and transformed with hop
``batch``, which yields exactly the hop-1 transforms.

Method "cycles" (the default, [ours], issue 19). The rule "at least P_min peaks" is about
cycles, and real screwing is short: a cap turned 4–7 times at 0.7–1.5 Hz is a 3–8 s phase,
shorter than the 9.5 s window, whose resolution (1 / 9.5 s) and whose span (up to ten cycles
of a fast twist) then no longer fit the phase. A phase of duration D resolves only 1 / D Hz
(stated in a warning for phases shorter than ``window_s``). So:

1. Spectral evidence with a window in cycles: at each frequency f from F_min = P_min / D
   (and 1 / window_s) to ``max_frequency_hz``, a Hann window of ``window_cycles`` cycles
   (3 = P_min; at most ``window_s``) slides over the phase, and at each position the
   fraction of the window's variance a sinusoid at f explains is computed (1 for a pure
   sinusoid; broadband noise and a single bump explain little at any one frequency). Frames
   whose best frequency explains at least ``fit_min`` form candidate intervals.
2. A second, independent estimate must agree, within ``agreement`` or the window's
   resolution (1 / window, a third of f for three cycles): the period of the signal itself
   (the smoothed area's level crossings between its peaks and troughs) or the
   autocorrelation of the area (and of the wrist roll, which a twist drives, when given).
   ``evidence`` says which agreed.
3. The cycles are counted on the signal: peaks and troughs of the area smoothed below 3 f,
   of prominence at least ``extreme_fraction`` of the interval's range, extended to
   neighbours that follow within a period plus ``max_pause_s`` (a regrip between twists),
   then chained so that peaks and troughs alternate (:func:`_cycle_chain`: a reversal under
   ``wobble_fraction`` of the typical swing is a wobble of one held level, a larger one a
   missed extreme; an end extreme short of ``edge_swing_fraction`` of the next swing is the
   grip held before or after the twists, not a cycle); the cycles are the peaks or the
   troughs, whichever are more, at least P_min, and their median swing must be
   ``min_swing_to_noise`` times the noise s.d. The frequency is 1 / the mean crossing
   spacing, pauses (spacings over ``pause_factor`` times the lower quartile) left out (the
   spectral frequency, which sees the pauses, must lie between it and the rate with them); the
   interval runs from half a period before the first crossing of the mid level to half a
   period after the last.

The paper's spectrogram is still computed in both methods (for the plots of Fig. 12/13);
``method="paper"`` reports its intervals as before.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import (
    ShortTimeFFT,
    butter,
    fftconvolve,
    find_peaks,
    get_window,
    hilbert,
    sosfiltfilt,
)

from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.profiles import check_uniform_timeline

__all__ = [
    "RepetitionError",
    "RepetitionConfig",
    "RepetitiveInterval",
    "Repetition",
    "detect_repetition",
]


_SLICES_PER_CHUNK = 16


class RepetitionError(GrasptraceError):
    """The inputs of the repetition analysis are malformed."""


@dataclass(frozen=True)
class RepetitionConfig:
    """Parameters of the spectrogram analysis (analysis.md §6).

    Attributes
    ----------
    window_s : float
        Duration of each short-time transform, s (paper: 19 frames of 0.5 s).
    min_window_s : float
        [ours] a manipulation phase shorter than ``window_s`` is analysed with a window as
        long as the phase, s, down to this duration; shorter phases are not analysed (the
        paper's window was about as long as its screwing phase, and a screwing phase of a few
        cycles is often shorter than 9.5 s).
    window : str
        Window function (any name of :func:`scipy.signal.get_window`).
    p_min : float
        Least number of cycles within a manipulation phase [paper: 3].
    ignore_low_bins : int
        The DC and first non-zero frequency bins (of spacing 1 / window_s) are ignored
        [paper: 2 bins].
    max_frequency_hz : float
        [ours] highest frequency considered and averaged, Hz.
    peak_to_mean_ratio : float
        [ours] a peak counts when it exceeds this times the frame's average magnitude
        [paper: 1].
    require_local_max : bool
        [ours] a counting peak must be a local maximum of the magnitude.
    detrend : str or None
        [ours] "linear", "constant" or None: trend removed from each window.
    zero_padding : int
        [ours] FFT length = zero_padding × window length (finer bins for the peak frequency).
    merge_gap_windows : float
        [ours] counting stretches closer than this many windows are merged.
    min_interval_windows : float
        [ours] intervals shorter than this many windows are dropped.
    refine_edges : bool
        [ours] refine the interval ends on the band-passed area's envelope.
    band_relative_halfwidth : float
        [ours] half width of that band, relative to the dominant frequency.
    envelope_fraction : float
        [ours] ends are where the envelope crosses this fraction of its median in the interval.
    batch : int
        Number of shifted copies transformed together (speed only; the result is the same).
    method : str
        [ours] ``"cycles"`` (default): the spectrogram with a window in cycles in short phases,
        confirmed by the autocorrelation, cycles counted on the signal (module docstring);
        ``"paper"``: the paper's spectrogram rule alone (with the adaptations above and the
        phase-long window down to ``min_window_s``).
    window_cycles : float
        [ours] "cycles": in a phase shorter than ``window_s`` the window holds this many
        cycles of the phase's spectral peak (the paper's P_min: the window sees the cycles the
        rule asks for).
    acf_min : float
        [ours] "cycles": least normalized autocorrelation at the period.
    agreement : float
        [ours] "cycles": the autocorrelation's frequency must lie within this fraction of the
        spectrogram's, or within half the window's frequency resolution if that is wider.
    extreme_fraction : float
        [ours] "cycles": a peak or trough of the smoothed area counts as a cycle when its
        prominence is at least this fraction of the interval's 5–95 % range.
    max_cycle_cv : float
        [ours] "cycles": largest coefficient of variation of the cycle durations (pauses left
        out); a person's twists vary by several percent, noise crossings by about 50 %.
    edge_swing_fraction : float
        [ours] "cycles": an extreme at an end of the cycles whose swing to its neighbour is
        less than this fraction of the neighbour's next swing is a level held before or after
        the twisting (half a swing from the twists' extremes), not a cycle's extreme.
    min_swing_to_noise : float
        [ours] "cycles": the cycles' median swing must be at least this many times the noise
        s.d. below the smoothing cut-off (the robust s.d. of the area above the cut-off in the
        phase, scaled as white noise to the band below it): a twist moves the fingertips far
        beyond the sensor noise, while a still hold's smoothed noise has extremes too.
    wobble_fraction : float
        [ours] "cycles": a reversal of the smoothed area smaller than this fraction of the
        median peak-to-trough swing is a wobble of one held level (not a cycle's extreme);
        a larger one between two peaks (troughs) is a cycle's extreme that fell short of the
        peak detector's prominence, and counts.
    min_samples_per_cycle : float
        [ours] "cycles": frequencies above fs / this are not analysed (a cycle's extremes
        and crossings need several samples; near the Nyquist frequency noise looks periodic).
    fit_min, frequency_step, edge_margin_s, max_pause_s : float
        [ours] "cycles": least fraction of a window's variance the sinusoid must explain;
        relative step of the frequency grid; how far beyond a phase end its extremes are
        looked for, s; longest regrip pause between two twists, s.
    pause_factor : float
        [ours] "cycles": spacings of the extremes longer than this times their median are
        pauses (a regrip between twists) and are left out of the period.
    """

    window_s: float = 9.5
    min_window_s: float = 4.0
    window: str = "hann"
    p_min: float = 3.0
    ignore_low_bins: int = 2
    max_frequency_hz: float = 3.0
    peak_to_mean_ratio: float = 3.0
    require_local_max: bool = True
    detrend: str | None = "linear"
    zero_padding: int = 2
    merge_gap_windows: float = 1.0
    min_interval_windows: float = 0.5
    refine_edges: bool = True
    band_relative_halfwidth: float = 0.5
    envelope_fraction: float = 0.5
    batch: int = 128
    method: str = "cycles"
    window_cycles: float = 3.0
    acf_min: float = 0.3
    agreement: float = 0.15
    extreme_fraction: float = 0.35
    pause_factor: float = 1.3
    fit_min: float = 0.5
    edge_margin_s: float = 0.3
    max_pause_s: float = 1.0
    max_cycle_cv: float = 0.3
    edge_swing_fraction: float = 0.8
    min_swing_to_noise: float = 7.0
    wobble_fraction: float = 0.5
    min_samples_per_cycle: float = 6.0
    frequency_step: float = 0.03

    def __post_init__(self) -> None:
        if not self.window_s > 0.0:
            raise ConfigError(f"RepetitionConfig.window_s must be > 0 s, found {self.window_s}")
        if not self.max_frequency_hz > 0.0:
            raise ConfigError(
                f"RepetitionConfig.max_frequency_hz must be > 0, found {self.max_frequency_hz}"
            )
        if self.detrend not in ("linear", "constant", None):
            raise ConfigError(
                f"RepetitionConfig.detrend must be 'linear', 'constant' or None, found "
                f"{self.detrend!r}"
            )
        if self.zero_padding < 1 or self.batch < 1 or self.ignore_low_bins < 0:
            raise ConfigError(
                "RepetitionConfig.zero_padding and batch must be >= 1 and ignore_low_bins >= 0, "
                f"found {self.zero_padding}, {self.batch}, {self.ignore_low_bins}"
            )
        if self.method not in ("cycles", "paper"):
            raise ConfigError(
                f"RepetitionConfig.method must be 'cycles' or 'paper', found {self.method!r}"
            )
        if not self.window_cycles >= 1.0 or not 0.0 < self.extreme_fraction < 1.0:
            raise ConfigError(
                "RepetitionConfig.window_cycles must be >= 1 and extreme_fraction in (0, 1), "
                f"found {self.window_cycles}, {self.extreme_fraction}"
            )
        if not self.agreement > 0.0 or not self.pause_factor > 1.0 or not self.acf_min < 1.0:
            raise ConfigError(
                "RepetitionConfig.agreement must be > 0, pause_factor > 1 and acf_min < 1"
            )
        if not 0.0 < self.band_relative_halfwidth < 1.0 or not 0.0 < self.envelope_fraction < 1.0:
            raise ConfigError(
                "RepetitionConfig.band_relative_halfwidth and envelope_fraction must be in (0, 1)"
            )


@dataclass(frozen=True)
class RepetitiveInterval:
    """One interval of repetitive motion.

    Attributes
    ----------
    start, end : float
        s.
    frequency_hz : float
        "paper": dominant frequency (median of the counting peaks), Hz. "cycles": 1 / the mean
        spacing of the signal's peaks and troughs, pauses left out (the autocorrelation's
        frequency when there are too few), Hz.
    cycles : float
        "paper": frequency_hz × (end − start). "cycles": the number of cycles counted on the
        signal (peaks or troughs of the smoothed area, whichever are more).
    phase_index : int
        Index of the manipulation interval it lies in.
    evidence : str
        What found it: the spectrogram and its window, and (for "cycles") the autocorrelation
        that agreed (of the area and/or the wrist roll, with r and its frequency).
    window_s : float
        Spectrogram window, s (its frequency resolution is 1 / window_s).
    autocorrelation : float or None
        "cycles": normalized autocorrelation at the period (the best agreeing signal); None for
        "paper".
    """

    start: float
    end: float
    frequency_hz: float
    cycles: float
    phase_index: int
    evidence: str = "spectrogram"
    window_s: float = 9.5
    autocorrelation: float | None = None


@dataclass(frozen=True)
class Repetition:
    """Result of the repetition analysis.

    Attributes
    ----------
    intervals : tuple of RepetitiveInterval
    times : (m,) float
        Centres of the computed transforms, s (every frame of the analysed phases).
    freqs : (k,) float
        Frequencies of the spectrogram rows, Hz (0 to max_frequency_hz).
    magnitude : (k, m) float
        Spectrogram magnitude, m² (window-normalized: a sinusoid of amplitude a gives ~a).
    peak_times, peak_freqs, peak_magnitudes : (p,) float
        The counting peaks (s, Hz, m²), for plots like the paper's Fig. 12/13.
    warnings : tuple of str
    """

    intervals: tuple[RepetitiveInterval, ...]
    times: np.ndarray
    freqs: np.ndarray
    magnitude: np.ndarray
    peak_times: np.ndarray
    peak_freqs: np.ndarray
    peak_magnitudes: np.ndarray
    warnings: tuple[str, ...] = field(default=())


def _detrender(n_win: int, kind: str | None):
    if kind is None:
        return None
    kc = np.arange(n_win, dtype=float) - 0.5 * (n_win - 1)
    kk = float(kc @ kc)

    def detr(x: np.ndarray) -> np.ndarray:
        mean = x.mean(axis=-1, keepdims=True)
        if kind == "constant":
            return x - mean
        slope = (x @ kc)[..., None] / kk
        return x - mean - slope * kc

    return detr


def _spectrogram(xp: np.ndarray, pad: int, c0: int, c1: int, sft: ShortTimeFFT, cfg, n_keep, detr):
    """|STFT| (n_keep, c1 - c0) for windows centred at original frames c0..c1-1.

    ``xp`` is the signal padded by ``pad`` samples at each end.
    """
    L = c1 - c0
    H = sft.hop
    mid = sft.m_num_mid
    out = np.empty((n_keep, L))
    step = H * _SLICES_PER_CHUNK  # bounded memory: H x f_pts x slices complex values
    for c in range(c0, c1, step):  # loop over chunks of thousands of frames
        m = min(step, c1 - c)
        P = -(-m // H)
        need = (P - 1) * H + sft.m_num
        starts = c + pad - mid + np.arange(H)
        rows = np.lib.stride_tricks.sliding_window_view(xp, need)[starts]
        S = sft.stft_detrend(rows, detr, p0=0, p1=P, k_offset=mid)  # (H, f, P)
        mag = np.abs(S[:, :n_keep, :]).transpose(1, 2, 0).reshape(n_keep, P * H)
        out[:, c - c0 : c - c0 + m] = mag[:, :m]
    return out


def _runs(mask: np.ndarray) -> np.ndarray:
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1], axis=1)


def _check_inputs(t, area, roll):
    t = np.asarray(t, dtype=float)
    try:
        dt = check_uniform_timeline(t)
    except GrasptraceError as exc:
        raise RepetitionError(str(exc)) from exc
    n = t.size
    arrays = []
    for name, v in (("area", area), ("roll", roll)):
        if v is None:
            arrays.append(None)
            continue
        x = np.asarray(v, dtype=float)
        if x.shape != (n,):
            raise RepetitionError(f"{name} must have shape ({n},), found {x.shape}")
        if not np.all(np.isfinite(x)):
            raise RepetitionError(
                f"{name} must be finite, found {int(np.sum(~np.isfinite(x)))} non-finite"
            )
        arrays.append(x)
    return t, dt, arrays[0], arrays[1]


def detect_repetition(
    t: np.ndarray,
    area: np.ndarray,
    manipulation_intervals,
    config: RepetitionConfig = RepetitionConfig(),
    *,
    roll: np.ndarray | None = None,
) -> Repetition:
    """Find repetitive motion (e.g. screwing) in the manipulation phases.

    Parameters
    ----------
    t : (n,) float
        Uniform timeline, s.
    area : (n,) float
        Fingertip polygon area, m² (finite).
    manipulation_intervals : sequence of (t0, t1)
        Manipulation phases, s (e.g. ``[s.manipulation for s in segmentation.subtasks]``).
    config : RepetitionConfig
        ``method="paper"``: the paper's spectrogram rule alone; ``"cycles"`` (default): see
        the module docstring.
    roll : (n,) float, optional
        Wrist roll angle, rad (finite; unwrapped). With ``method="cycles"`` its
        autocorrelation is a further independent periodicity estimate: an interval is
        reported when the area's or the roll's autocorrelation agrees with the spectrogram.

    Returns
    -------
    Repetition
        Phases too short to analyse are skipped with a warning.

    Raises
    ------
    RepetitionError
        On wrong shapes, non-finite values or a non-uniform timeline.
    """
    t, dt, x, roll = _check_inputs(t, area, roll)
    n = t.size
    cfg = config
    fs = 1.0 / dt
    n_win = int(round(cfg.window_s * fs))
    n_win += 1 - n_win % 2  # odd: one sample at the centre
    warnings: list[str] = []
    if n_win < 5:
        raise RepetitionError(
            f"the window of {cfg.window_s} s holds only {n_win} samples at {fs:.3g} Hz"
        )
    mfft = cfg.zero_padding * n_win  # one frequency grid for every window length
    batch = max(1, min(cfg.batch, n))
    freqs_all = np.fft.rfftfreq(mfft, dt)
    f_max = min(cfg.max_frequency_hz, 0.5 * fs)
    n_keep = int(np.searchsorted(freqs_all, f_max, side="right")) + 1
    n_keep = min(n_keep, freqs_all.size)
    freqs = freqs_all[:n_keep]
    setups: dict[int, tuple] = {}

    def setup(n_w: int) -> tuple:
        """(transform, detrender, band bins, lowest counted frequency) of a window length."""
        if n_w not in setups:
            win = get_window(cfg.window, n_w, fftbins=False)
            sft = ShortTimeFFT(win, hop=batch, fs=fs, mfft=mfft, scale_to="magnitude")
            f_low = cfg.ignore_low_bins / (n_w * dt)
            # The band needs a bin above it for the local-maximum test.
            band = (freqs >= f_low - 1e-12) & (freqs <= f_max) & (np.arange(n_keep) < n_keep - 1)
            setups[n_w] = (sft, _detrender(n_w, cfg.detrend), np.flatnonzero(band), f_low)
        return setups[n_w]

    if not setup(n_win)[2].size:
        raise RepetitionError(
            f"no frequency bin between {setup(n_win)[3]:.3g} Hz (ignored low bins) and "
            f"{f_max:.3g} Hz"
        )
    n_min = int(round(cfg.min_window_s * fs))
    n_min += 1 - n_min % 2
    pad = n_win + batch  # the last chunk may overrun the end by up to batch - 1 frames
    xp = np.pad(x, pad, mode="reflect")
    # scale_to="magnitude" scales by 1/sum(win): a sinusoid of amplitude a peaks at a/2.
    scale = 2.0
    df = freqs_all[1] - freqs_all[0]

    def counting(i0: int, i1: int, n_w: int, duration: float):
        """Spectrogram of frames i0..i1-1 with an n_w window and the paper's counting rule."""
        sft, detr, k_band, _ = setup(n_w)
        mag = scale * _spectrogram(xp, pad, i0, i1, sft, cfg, n_keep, detr)  # (k, L)
        mb = mag[k_band]
        if cfg.require_local_max:
            lo = mag[k_band - 1]
            hi = mag[np.minimum(k_band + 1, n_keep - 1)]
            is_peak = (mb > lo) & (mb >= hi)
        else:
            is_peak = np.ones_like(mb, dtype=bool)
        cand = np.where(is_peak, mb, -np.inf)
        j = np.argmax(cand, axis=0)
        cols = np.arange(mb.shape[1])
        peak = cand[j, cols]
        mean = mb.mean(axis=0)
        f_peak = _interpolated_peak(mag, k_band[j], cols, n_keep) * df
        f_min = cfg.p_min / duration
        counts = np.isfinite(peak) & (peak > cfg.peak_to_mean_ratio * mean) & (f_peak >= f_min)
        return mag, counts, f_peak, peak

    def runs_of(counts: np.ndarray, n_w: int) -> np.ndarray:
        runs = _runs(counts)
        if not runs.size:
            return runs
        gap = cfg.merge_gap_windows * n_w
        keep = np.concatenate(([True], (runs[1:, 0] - runs[:-1, 1] - 1) >= gap))
        ends = np.maximum.reduceat(runs[:, 1], np.flatnonzero(keep))
        runs = np.stack([runs[keep, 0], ends], axis=1)
        return runs[(runs[:, 1] - runs[:, 0] + 1) >= cfg.min_interval_windows * n_w]

    times, mags, p_t, p_f, p_m = [], [], [], [], []
    intervals: list[RepetitiveInterval] = []
    for ph, (a0, a1) in enumerate(manipulation_intervals):
        i0 = int(np.searchsorted(t, float(a0), side="left"))
        i1 = int(np.searchsorted(t, float(a1), side="right"))
        duration = float(a1) - float(a0)
        where = f"manipulation phase {ph} ({float(a0):.2f}–{float(a1):.2f} s)"
        n_ph = (i1 - i0) - (1 - (i1 - i0) % 2)  # odd
        if cfg.method == "paper":
            # [ours] A phase shorter than the window is analysed with a window as long as the
            # phase (odd length), down to min_window_s; the frequency grid stays the same.
            n_w = min(n_win, n_ph)
            if n_w < max(n_min, 5):
                warnings.append(
                    f"{where} is shorter than the shortest spectrogram window "
                    f"({cfg.min_window_s} s): not analysed for repetition"
                )
                continue
            if n_w < n_win:
                warnings.append(
                    f"{where} is shorter than the {cfg.window_s} s spectrogram window: "
                    f"analysed with a {n_w * dt:.2f} s window"
                )
            how = f"spectrogram ({n_w * dt:.2f} s window)"
        else:
            # [ours] The rule "at least p_min peaks" is about cycles: a phase of p_min cycles
            # at the highest frequency considered is the shortest that can hold one.
            if n_ph < 5 or duration < cfg.p_min / f_max:
                warnings.append(
                    f"{where} is shorter than {cfg.p_min:g} cycles at {f_max:g} Hz: not "
                    "analysed for repetition"
                )
                continue
            # A cycle's extremes and crossings need several samples: near the Nyquist
            # frequency noise looks like oscillation.
            f_top = min(f_max, fs / cfg.min_samples_per_cycle)
            found = _cycles_in_phase(t, x, roll, i0, i1, fs, f_top, cfg)
            for item in found:
                if isinstance(item, str):
                    warnings.append(f"{where}: {item}")
                else:
                    intervals.append(dataclasses.replace(item, phase_index=ph))
            if duration < cfg.window_s:
                warnings.append(
                    f"{where} is shorter than the {cfg.window_s} s window: its spectrum "
                    f"resolves {1.0 / duration:.2f} Hz (1 / {duration:.2f} s); analysed with "
                    f"windows of {cfg.window_cycles:g} cycles"
                )
            # The paper's spectrogram is still computed, for the plots (Fig. 12/13).
            n_w = min(n_win, n_ph)
            if n_w < max(n_min, 5):
                continue
            how = ""
        mag, counts, f_peak, peak = counting(i0, i1, n_w, duration)
        times.append(t[i0:i1])
        mags.append(mag)
        p_t.append(t[i0:i1][counts])
        p_f.append(f_peak[counts])
        p_m.append(peak[counts])
        if cfg.method != "paper":
            continue
        for r0, r1 in runs_of(counts, n_w):
            sel = counts[r0 : r1 + 1]
            f_spec = float(np.median(f_peak[r0 : r1 + 1][sel]))
            s, e = i0 + int(r0), i0 + int(r1)
            if cfg.refine_edges:
                s, e = _refine_edges(x, fs, i0, i1, s, e, f_spec, n_w, cfg)
            start, end = float(t[s]), float(t[e])
            intervals.append(
                RepetitiveInterval(
                    start=start,
                    end=end,
                    frequency_hz=f_spec,
                    cycles=f_spec * (end - start),
                    phase_index=ph,
                    evidence=how,
                    window_s=n_w * dt,
                )
            )

    def cat(parts):
        return np.concatenate(parts) if parts else np.zeros(0)

    return Repetition(
        intervals=tuple(intervals),
        times=cat(times),
        freqs=freqs,
        magnitude=np.concatenate(mags, axis=1) if mags else np.zeros((n_keep, 0)),
        peak_times=cat(p_t),
        peak_freqs=cat(p_f),
        peak_magnitudes=cat(p_m),
        warnings=tuple(warnings),
    )


def _interpolated_peak(mag: np.ndarray, k: np.ndarray, cols: np.ndarray, n_keep: int):
    """Parabolic interpolation of the log magnitude around peak bins ``k``, in bins."""
    km = np.clip(k, 1, n_keep - 2)
    y0 = np.log(np.maximum(mag[km - 1, cols], 1e-300))
    y1 = np.log(np.maximum(mag[km, cols], 1e-300))
    y2 = np.log(np.maximum(mag[km + 1, cols], 1e-300))
    den = y0 - 2.0 * y1 + y2
    delta = np.where(den < 0.0, 0.5 * (y0 - y2) / np.where(den < 0.0, den, -1.0), 0.0)
    return km + np.clip(delta, -0.5, 0.5)


def _cycles_spectrogram(y: np.ndarray, fs: float, freqs: np.ndarray, cfg):
    """Sinusoid fit in windows of ``window_cycles`` cycles at each frequency.

    Parameters
    ----------
    y : (m,) float
        One phase of the signal.
    freqs : (k,) float
        Frequencies, Hz; the window at f lasts window_cycles / f (at most ``window_s``).

    Returns
    -------
    (k, m) float
        The fraction of the window's (weighted) variance that a sinusoid at f explains (1 for
        a pure sinusoid, near 0 for broadband noise); NaN where the window does not fit in the
        phase (internal only: the caller masks it).
    """
    m = y.size
    out = np.full((freqs.size, m), np.nan)
    for j, f in enumerate(freqs):  # loop over the ~80 frequencies, vectorized over frames
        n_w = int(round(min(cfg.window_cycles / f, cfg.window_s) * fs))
        n_w += 1 - n_w % 2
        if n_w > m or n_w < 5:
            continue
        w = get_window(cfg.window, n_w, fftbins=False)
        e = w * np.exp(-2j * np.pi * f * np.arange(n_w) / fs)
        sw = w.sum()
        # 'valid' correlations: one value per window position (centre = start + n_w // 2).
        s_y = fftconvolve(y, w[::-1], mode="valid") / sw
        s_yy = fftconvolve(y * y, w[::-1], mode="valid") / sw
        c = fftconvolve(y, e[::-1], mode="valid") - s_y * e.sum()  # the window's mean removed
        var = np.maximum(s_yy - s_y**2, 1e-300)
        amp2 = (2.0 * np.abs(c) / sw) ** 2
        h = n_w // 2
        out[j, h : h + c.size] = np.minimum(amp2 / (2.0 * var), 1.0)
    return out


def _cycles_in_phase(t, x, roll, i0, i1, fs, f_max, cfg) -> list:
    """Method "cycles" in one phase: intervals (phase_index to be set) and notes (str)."""
    y = x[i0:i1]
    m = y.size
    duration = m / fs
    f_lo = max(cfg.p_min / duration, 1.0 / cfg.window_s)
    if f_lo >= f_max:
        return [f"{cfg.p_min:g} cycles do not fit below {f_max:g} Hz: not analysed"]
    n_f = max(2, int(np.ceil(np.log(f_max / f_lo) / np.log(1.0 + cfg.frequency_step))) + 1)
    freqs = f_lo * (f_max / f_lo) ** np.linspace(0.0, 1.0, n_f)
    # [ours] The fit only needs the band up to f_max: it is computed at about 6 f_max samples
    # per second (anti-aliased), a speed-up of fs / (6 f_max), not a change of result.
    q = max(1, int(fs / (6.0 * f_max)))
    if q > 1 and m > 15:
        sos = butter(4, 0.4 * fs / q, btype="lowpass", fs=fs, output="sos")
        yd = sosfiltfilt(sos, y)[::q]
    else:
        q, yd = 1, y
    fs_d = fs / q
    fit = _cycles_spectrogram(yd, fs_d, freqs, cfg)
    valid = np.isfinite(fit)
    fz = np.where(valid, fit, -1.0)
    # The best frequency of each frame, a local maximum over frequency.
    up = np.vstack([fz[:1] * 0 - 1.0, fz[:-1]])
    down = np.vstack([fz[1:], fz[:1] * 0 - 1.0])
    fz = np.where((fz >= up) & (fz >= down), fz, -1.0)
    j = np.argmax(fz, axis=0)
    best = fz[j, np.arange(yd.size)]
    counts = best >= cfg.fit_min
    out: list = []
    runs = _runs(counts)
    if not runs.size:
        return out
    f_best = freqs[j]
    # Merge stretches closer than one window of their frequency.
    groups = [list(runs[0])]
    for r0, r1 in runs[1:]:
        f_prev = float(np.median(f_best[groups[-1][0] : groups[-1][1] + 1]))
        if r0 - groups[-1][1] - 1 < cfg.window_cycles / f_prev * fs_d:
            groups[-1][1] = r1
        else:
            groups.append([r0, r1])
    for r0, r1 in groups:
        sel = counts[r0 : r1 + 1]
        f_spec = float(np.median(f_best[r0 : r1 + 1][sel]))
        fit_med = float(np.median(best[r0 : r1 + 1][sel]))
        r0, r1 = int(r0) * q, min(int(r1) * q + q - 1, m - 1)  # back to the full rate
        half = int(round(0.5 * min(cfg.window_cycles / f_spec, cfg.window_s) * fs))
        s, e = i0 + max(r0 - half, 0), i0 + min(r1 + half, m - 1)
        if (e - s) / fs < cfg.p_min / f_spec * 0.9:
            continue  # the counting frames span fewer than p_min cycles
        w_s = min(cfg.window_cycles / f_spec, cfg.window_s)
        iv = _confirm(t, x, roll, i0, i1, s, e, f_spec, 1.0 / w_s, f_max, cfg)
        how = (
            f"sinusoid fit in windows of {cfg.window_cycles:g} cycles ({w_s:.2f} s at "
            f"{f_spec:.2f} Hz, fit {fit_med:.2f})"
        )
        if isinstance(iv, str):
            out.append(f"{how} but {iv}")
            continue
        if any(
            isinstance(o, RepetitiveInterval) and o.start < iv.end and iv.start < o.end for o in out
        ):
            continue  # the same cycles, reached from another stretch of the fit
        out.append(dataclasses.replace(iv, evidence=f"{how} + {iv.evidence}", window_s=w_s))
    return out


def _autocorrelation(y: np.ndarray) -> np.ndarray:
    """Normalized, unbiased autocorrelation of a detrended series, lags 0..m-1."""
    m = y.size
    spec = np.fft.rfft(y, 2 * m)
    ac = np.fft.irfft(np.abs(spec) ** 2, 2 * m)[:m]
    if not ac[0] > 0.0:
        return np.zeros(m)
    return ac / ac[0] * m / np.maximum(m - np.arange(m), 1)


def _acf_period(y: np.ndarray, fs: float, f_spec: float):
    """(frequency, r) of the autocorrelation's highest local maximum near lag 1 / f_spec.

    Lags from 0.5 to 1.5 periods are searched, at most half the series (so that at least as
    many samples overlap as the lag spans); None when there is no local maximum there.
    """
    m = y.size
    k = np.arange(m, dtype=float) - 0.5 * (m - 1)
    y = y - y.mean() - (y @ k) / (k @ k) * k
    r = _autocorrelation(y)
    lo = max(1, int(np.floor(0.5 * fs / f_spec)))
    hi = min(int(np.ceil(1.5 * fs / f_spec)), m // 2)
    if hi - lo < 2:
        return None
    seg = r[lo - 1 : hi + 2]
    inner = (seg[1:-1] > seg[:-2]) & (seg[1:-1] >= seg[2:])
    if not inner.any():
        return None
    cand = np.flatnonzero(inner)
    j = int(cand[np.argmax(seg[1:-1][cand])]) + lo
    y0, y1, y2 = r[j - 1], r[j], r[min(j + 1, m - 1)]
    den = y0 - 2.0 * y1 + y2
    delta = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) if den < 0.0 else 0.0
    return fs / (j + delta), float(y1)


def _extremes(xs: np.ndarray, fs: float, f: float, prominence: float):
    """Peak and trough indices of a smoothed series: one per cycle at frequency f at most."""
    if not prominence > 0.0:
        return np.zeros(0, int), np.zeros(0, int)
    kw = dict(distance=max(1, int(0.5 * fs / f)), prominence=prominence)
    return find_peaks(xs, **kw)[0], find_peaks(-xs, **kw)[0]


def _crossing_gaps(xs, pk, tr, fs, f_spec, pause_factor):
    """Cycle durations, s: spacings of the upward and of the downward crossings of the level
    halfway between the peaks and the troughs (sharper in time than the extremes, which lie
    anywhere on a plateau), pauses left out; the crossings themselves, in samples of ``xs``
    (sorted, first of close crossings only); and all the spacings, pauses included.

    The level follows the extremes (a straight line through the peaks' values and one through
    the troughs'), so that a slow drift of the area does not move the crossings. A spacing
    longer than ``pause_factor`` times the lower quartile is a pause (a regrip between twists)
    and does not count.
    """
    if pk.size == 0 or tr.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    i = np.arange(xs.size, dtype=float)

    def line(idx):  # straight line through the extremes' values (constant for one)
        if idx.size < 2:
            return np.full(xs.size, float(xs[idx].mean()))
        c = np.polyfit(idx.astype(float), xs[idx], 1)
        return c[0] * i + c[1]

    d = xs - 0.5 * (line(pk) + line(tr))
    lo, hi = int(min(pk[0], tr[0])), int(max(pk[-1], tr[-1]))
    d = d[lo : hi + 1]
    k = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1]))
    tc = (k + d[k] / (d[k] - d[k + 1])) / fs  # linear interpolation of the crossing
    rising = d[k + 1] > d[k]
    gaps, kept = [], []
    for sel in (rising, ~rising):
        c = tc[sel]
        if c.size > 1:  # noise may cross twice on one edge: keep the first of close crossings
            c = c[np.concatenate(([True], np.diff(c) > 0.25 / f_spec))]
        gaps.append(np.diff(c))
        kept.append(c)
    g = np.concatenate(gaps)
    crossings = lo + fs * np.sort(np.concatenate(kept))
    if g.size == 0:
        return g, crossings, g
    return g[g <= pause_factor * np.percentile(g, 25)], crossings, g


def _cycle_chain(xs, ext, is_pk, cfg):
    """The cycles' extremes: an alternating sequence of peaks and troughs.

    Parameters
    ----------
    xs : (m,) float
        The smoothed area, m².
    ext : (k,) int
        Sorted indices of its extremes (peaks and troughs) in the interval.
    is_pk : (k,) bool
        Which of them are peaks.

    Returns
    -------
    chain : (c,) int
        Sorted indices of the cycles' extremes (peaks and troughs alternate).
    chain_is_pk : (c,) bool

    Notes
    -----
    A twist swings the grip between two levels (closed while turning, open while returning),
    so the cycles' extremes alternate, each a swing from the last. The extremes are taken in
    order with a hysteresis of ``wobble_fraction`` of the typical (median) peak-to-trough
    swing: a reversal smaller than that is a wobble of one held level (e.g. the hand open
    during a regrip pause) and is passed over, the more extreme of the level's points kept;
    between two extremes of one kind, a reversal at least that large is a cycle's extreme
    that fell short of the peak detector's prominence, and is put in. Then, at each end, an
    extreme whose swing to its neighbour is less than ``edge_swing_fraction`` of the
    neighbour's next swing is a level the grip holds before or after twisting (near the
    twists' mid level, about half a swing from their extremes), not the extreme of a cycle,
    and is dropped. A loop over the few extremes of one interval, not over frames.
    """
    if ext.size < 2:
        return ext, is_pk
    v = xs[ext]
    alt = is_pk[1:] != is_pk[:-1]
    typical = float(np.median(np.abs(np.diff(v))[alt])) if alt.any() else 0.0
    h = cfg.wobble_fraction * typical
    # 1. Alternation: between two extremes of one kind, a missed opposite one is put in when
    #    it reverses by at least h; otherwise the two are one held level (the more extreme
    #    point kept).
    chain, kinds = [int(ext[0])], [bool(is_pk[0])]
    for j, pk_j in zip(ext[1:], is_pk[1:], strict=True):
        j, pk_j = int(j), bool(pk_j)
        if pk_j != kinds[-1]:
            chain.append(j)
            kinds.append(pk_j)
            continue
        sign = 1.0 if pk_j else -1.0
        k = chain[-1] + int(np.argmin(sign * xs[chain[-1] : j + 1]))
        depth = min(sign * (xs[chain[-1]] - xs[k]), sign * (xs[j] - xs[k]))
        if typical > 0.0 and depth >= h:
            chain += [k, j]
            kinds += [not pk_j, pk_j]
        elif sign * xs[j] > sign * xs[chain[-1]]:
            chain[-1] = j
    c, kp = list(chain), list(kinds)
    # 2. Wobbles: the smallest swing between two inner extremes, while it is below h, is
    #    taken out (both its extremes; each neighbour keeps the more extreme point of its
    #    level), so that the chain still alternates.
    while len(c) >= 4:
        sw = np.abs(np.diff(xs[np.array(c)]))[1:-1]
        i = int(np.argmin(sw)) + 1 if sw.size else -1
        if i < 0 or not sw[i - 1] < h:
            break
        for keep_at, drop in ((i - 1, i + 1), (i + 2, i)):
            sign = 1.0 if kp[keep_at] else -1.0
            if sign * xs[c[drop]] > sign * xs[c[keep_at]]:
                c[keep_at] = c[drop]
        del c[i : i + 2], kp[i : i + 2]
    c, kp = np.array(c, dtype=int), np.array(kp, dtype=bool)

    def swing(i, j):
        return abs(float(xs[c[i]] - xs[c[j]]))

    # 3. The ends: a held level, short of the neighbour's next swing, is dropped.
    lo, hi = 0, c.size - 1
    while hi - lo >= 2 and swing(lo, lo + 1) < cfg.edge_swing_fraction * swing(lo + 1, lo + 2):
        lo += 1
    while hi - lo >= 2 and swing(hi, hi - 1) < cfg.edge_swing_fraction * swing(hi - 1, hi - 2):
        hi -= 1
    return c[lo : hi + 1], kp[lo : hi + 1]


def _confirm(t, x, roll, i0, i1, s, e, f_spec, resolution, f_max, cfg):
    """Second, independent evidence and the signal's cycles for a spectral interval.

    The second estimate is the period of the signal itself: the spacing of the smoothed
    area's peaks and troughs, and the autocorrelation of the area (and of the wrist roll when
    given). At least one must agree with the spectral frequency within ``agreement`` or the
    window's resolution (1 / window), whichever is wider, and the signal must hold at least
    p_min cycles.

    Returns a :class:`RepetitiveInterval` (phase_index and window to be filled in) or the
    reason the interval is not confirmed.
    """
    fs = 1.0 / (t[1] - t[0])
    period = 1.0 / f_spec
    tol = max(cfg.agreement * f_spec, resolution)
    # Near a phase end the extremes are looked for up to the end and a little beyond it: the
    # hand closes on the object before the grasp and opens after the release, so a trough at
    # the end of the phase has a higher neighbour outside it.
    # The extremes are looked for over the whole phase and a little beyond its ends (the hand
    # closes on the object before the grasp and opens after the release, so a trough at an
    # end has a higher neighbour outside the phase), with the prominence the interval's own
    # range sets; the interval's extremes are then extended to their neighbours as long as
    # these follow within a period plus a regrip pause (a twist paused for a regrip goes on).
    margin = int(round(max(0.25 * period, cfg.edge_margin_s) * fs))
    a, b = max(i0 - margin, 0), min(i1 - 1 + margin, t.size - 1)
    f_cut = min(3.0 * f_spec, 0.45 * fs)
    xs = sosfiltfilt(butter(2, f_cut, btype="lowpass", fs=fs, output="sos"), x[a : b + 1])
    # The prominence is relative to the wider of the interval's and the whole phase's range
    # (5-95 %): a cycle must stand out from what the area does in the phase, so that a stretch
    # of noise, whose own range is small, cannot count its wiggles as cycles.
    core = xs[s - a : e - a + 1]
    phase = xs[i0 - a : i1 - a]
    span = max(
        float(np.percentile(core, 95) - np.percentile(core, 5)),
        float(np.percentile(phase, 95) - np.percentile(phase, 5)),
    )
    pk, tr = _extremes(xs, fs, f_spec, cfg.extreme_fraction * span)
    ext = np.sort(np.concatenate([pk, tr]))
    inside = np.flatnonzero((ext >= s - a) & (ext <= e - a))
    if inside.size == 0:
        return "no extremes of the area in the interval: not reported"
    step = (period + cfg.max_pause_s) * fs
    gap_ok = np.diff(ext) <= step
    lo, hi = int(inside[0]), int(inside[-1])
    while lo > 0 and gap_ok[lo - 1]:
        lo -= 1
    while hi < ext.size - 1 and gap_ok[hi]:
        hi += 1
    keep = ext[lo : hi + 1]
    # Cycles of the phase only: an extreme may lie just outside it (a plateau that reaches the
    # phase's end has its lowest point anywhere on it) by up to the edge margin.
    allow = int(round(min(0.25 * period, cfg.edge_margin_s) * fs))
    keep = keep[(keep >= i0 - a - allow) & (keep <= i1 - 1 - a + allow)]
    chain, is_pk = _cycle_chain(xs, keep, np.isin(keep, pk), cfg)
    pk, tr = chain[is_pk], chain[~is_pk]
    cycles = max(pk.size, tr.size)
    if cycles < cfg.p_min:
        return f"only {cycles} cycles in the signal (< {cfg.p_min:g}): not reported"
    # A twist moves the fingertips far beyond the sensor noise: the cycles' typical swing is
    # compared with the s.d. that the area's fluctuation above the smoothing band (sensor noise
    # and tremor; robust s.d. in the phase), taken as white, has below it. The wiggles of
    # smoothed noise that pass for extremes swing 1-5 times that s.d.; twists, 10 and more.
    resid = (x[a : b + 1] - xs)[i0 - a : i1 - a]
    nyquist = 0.5 * fs
    noise = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    noise *= np.sqrt(f_cut / max(nyquist - f_cut, 1e-12 * nyquist))
    swing = float(np.median(np.abs(np.diff(xs[chain]))))
    if noise > 0.0 and swing < cfg.min_swing_to_noise * noise:
        return (
            f"the cycles swing {swing / noise:.1f} times the noise s.d. "
            f"(< {cfg.min_swing_to_noise:g}): not reported"
        )
    gaps, crossings, all_gaps = _crossing_gaps(xs, pk, tr, fs, f_spec, cfg.pause_factor)
    if gaps.size == 0:
        return "no level crossings between the extremes: not reported"
    f_ext = float(1.0 / gaps.mean())
    cv = float(gaps.std() / gaps.mean()) if gaps.size > 1 else 0.0
    if cv > cfg.max_cycle_cv:
        # A rhythm is regular: a person's twists vary by several percent from one to the
        # next, the crossings of noise by about half their spacing.
        return (
            f"the area's cycles vary by {100 * cv:.0f} % (> {100 * cfg.max_cycle_cv:.0f} %): "
            "not reported"
        )
    # The cycles are counted on these extremes: they must follow the spectral rhythm. The
    # spectrum sees the regrip pauses as part of the rhythm, the crossings' rate leaves them
    # out: the spectral frequency must lie between the rate with the pauses and the rate
    # without them (the same when there is no pause), within the tolerance.
    f_all = float(1.0 / all_gaps.mean())
    if not (f_all - tol <= f_spec <= f_ext + tol and f_ext <= f_max):
        return (
            f"the area's extremes give {f_ext:.2f} Hz ({f_all:.2f} Hz with the pauses), not "
            f"within {tol:.2f} Hz of it: not reported"
        )
    evidence = [f"{cycles} cycles of the area at {f_ext:.2f} Hz"]
    r_best = None
    for name, sig in (("area", x), ("roll", roll)):
        if sig is None:
            continue
        got = _acf_period(sig[max(s, i0) : min(e, i1 - 1) + 1], fs, f_spec)
        if got is None:
            continue
        f_a, r = got
        if r >= cfg.acf_min and abs(f_a - f_spec) <= tol:
            evidence.append(f"autocorrelation of the {name} (r = {r:.2f} at {f_a:.2f} Hz)")
            r_best = r if r_best is None else max(r, r_best)
    # The ends: half a period before the first crossing of the mid level and after the last
    # (a sinusoid's extreme lies a quarter period from its crossings, but a twist's closed or
    # open extreme lies anywhere on a plateau, e.g. the grip held closed before the first
    # stroke; the crossing is where the first swing is under way), never beyond the
    # outermost extremes' quarter period.
    half, quarter = 0.5 * fs / f_ext, 0.25 * fs / f_ext
    s_i = max(float(crossings[0]) - half, float(chain[0]) - quarter)
    e_i = min(float(crossings[-1]) + half, float(chain[-1]) + quarter)
    start = float(t[min(max(a + int(round(s_i)), i0), i1 - 1)])
    end = float(t[max(min(a + int(round(e_i)), i1 - 1), i0)])
    return RepetitiveInterval(
        start=start,
        end=end,
        frequency_hz=f_ext,
        cycles=float(cycles),
        phase_index=-1,
        evidence=" + ".join(evidence),
        autocorrelation=r_best,
    )


def _refine_edges(x, fs, i0, i1, s, e, f0, n_win, cfg) -> tuple[int, int]:
    """Interval ends from the envelope of the phase's area band-passed around f0."""
    seg = x[i0:i1]
    lo = f0 * (1.0 - cfg.band_relative_halfwidth)
    hi = min(f0 * (1.0 + cfg.band_relative_halfwidth), 0.45 * fs)
    if seg.size < 16 or hi <= lo:
        return s, e
    sos = butter(2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    env = np.abs(hilbert(sosfiltfilt(sos, seg - seg.mean())))
    half = n_win // 2
    a, b = max(s - i0 - half, 0), min(e - i0 + half, seg.size - 1)
    core = env[s - i0 : e - i0 + 1]
    thr = cfg.envelope_fraction * float(np.median(core))
    above = env[a : b + 1] >= thr
    # The stretch above the threshold that contains the core's median point.
    mid = (s + e) // 2 - i0 - a
    if not above[mid]:
        return s, e
    below = np.flatnonzero(~above)
    left = below[below < mid]
    right = below[below > mid]
    s_new = a + (int(left[-1]) + 1 if left.size else 0)
    e_new = a + (int(right[0]) - 1 if right.size else b - a)
    return i0 + s_new, i0 + e_new
