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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import ShortTimeFFT, butter, get_window, hilbert, sosfiltfilt

from grasptrace.errors import GrasptraceError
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

    def __post_init__(self) -> None:
        if not self.window_s > 0.0:
            raise RepetitionError(f"RepetitionConfig.window_s must be > 0 s, found {self.window_s}")
        if not self.max_frequency_hz > 0.0:
            raise RepetitionError(
                f"RepetitionConfig.max_frequency_hz must be > 0, found {self.max_frequency_hz}"
            )
        if self.detrend not in ("linear", "constant", None):
            raise RepetitionError(
                f"RepetitionConfig.detrend must be 'linear', 'constant' or None, found "
                f"{self.detrend!r}"
            )
        if self.zero_padding < 1 or self.batch < 1 or self.ignore_low_bins < 0:
            raise RepetitionError(
                "RepetitionConfig.zero_padding and batch must be >= 1 and ignore_low_bins >= 0, "
                f"found {self.zero_padding}, {self.batch}, {self.ignore_low_bins}"
            )
        if not 0.0 < self.band_relative_halfwidth < 1.0 or not 0.0 < self.envelope_fraction < 1.0:
            raise RepetitionError(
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
        Dominant frequency (median of the counting peaks), Hz.
    cycles : float
        frequency_hz × (end − start).
    phase_index : int
        Index of the manipulation interval it lies in.
    """

    start: float
    end: float
    frequency_hz: float
    cycles: float
    phase_index: int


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


def detect_repetition(
    t: np.ndarray,
    area: np.ndarray,
    manipulation_intervals,
    config: RepetitionConfig = RepetitionConfig(),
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

    Returns
    -------
    Repetition
        Phases shorter than one window are skipped with a warning.

    Raises
    ------
    RepetitionError
        On wrong shapes, non-finite values or a non-uniform timeline.
    """
    t = np.asarray(t, dtype=float)
    try:
        dt = check_uniform_timeline(t)
    except GrasptraceError as exc:
        raise RepetitionError(str(exc)) from exc
    n = t.size
    x = np.asarray(area, dtype=float)
    if x.shape != (n,):
        raise RepetitionError(f"area must have shape ({n},), found {x.shape}")
    if not np.all(np.isfinite(x)):
        raise RepetitionError(
            f"area must be finite, found {int(np.sum(~np.isfinite(x)))} non-finite"
        )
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

    times, mags, p_t, p_f, p_m = [], [], [], [], []
    intervals: list[RepetitiveInterval] = []
    for ph, (a0, a1) in enumerate(manipulation_intervals):
        i0 = int(np.searchsorted(t, float(a0), side="left"))
        i1 = int(np.searchsorted(t, float(a1), side="right"))
        duration = float(a1) - float(a0)
        # [ours] A phase shorter than the window is analysed with a window as long as the
        # phase (odd length), down to min_window_s; the frequency grid stays the same.
        n_w = min(n_win, (i1 - i0) - (1 - (i1 - i0) % 2))
        if n_w < max(n_min, 5):
            warnings.append(
                f"manipulation phase {ph} ({float(a0):.2f}–{float(a1):.2f} s) is shorter than "
                f"the shortest spectrogram window ({cfg.min_window_s} s): not analysed for "
                "repetition"
            )
            continue
        if n_w < n_win:
            warnings.append(
                f"manipulation phase {ph} ({float(a0):.2f}–{float(a1):.2f} s) is shorter than the "
                f"{cfg.window_s} s spectrogram window: analysed with a {n_w * dt:.2f} s window"
            )
        sft, detr, k_band, _ = setup(n_w)
        mag = scale * _spectrogram(xp, pad, i0, i1, sft, cfg, n_keep, detr)  # (k, L)
        times.append(t[i0:i1])
        mags.append(mag)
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
        k = k_band[j]
        # Parabolic interpolation of the log magnitude around the peak bin.
        km = np.clip(k, 1, n_keep - 2)
        y0 = np.log(np.maximum(mag[km - 1, cols], 1e-300))
        y1 = np.log(np.maximum(mag[km, cols], 1e-300))
        y2 = np.log(np.maximum(mag[km + 1, cols], 1e-300))
        den = y0 - 2.0 * y1 + y2
        delta = np.where(den < 0.0, 0.5 * (y0 - y2) / np.where(den < 0.0, den, -1.0), 0.0)
        f_peak = (km + np.clip(delta, -0.5, 0.5)) * (freqs_all[1] - freqs_all[0])
        f_min = cfg.p_min / duration
        counts = np.isfinite(peak) & (peak > cfg.peak_to_mean_ratio * mean) & (f_peak >= f_min)
        p_t.append(t[i0:i1][counts])
        p_f.append(f_peak[counts])
        p_m.append(peak[counts])
        runs = _runs(counts)
        if not runs.size:
            continue
        gap = cfg.merge_gap_windows * n_w
        keep = np.concatenate(([True], (runs[1:, 0] - runs[:-1, 1] - 1) >= gap))
        ends = np.maximum.reduceat(runs[:, 1], np.flatnonzero(keep))
        runs = np.stack([runs[keep, 0], ends], axis=1)
        runs = runs[(runs[:, 1] - runs[:, 0] + 1) >= cfg.min_interval_windows * n_w]
        for r0, r1 in runs:
            sel = counts[r0 : r1 + 1]
            f0 = float(np.median(f_peak[r0 : r1 + 1][sel]))
            s, e = i0 + int(r0), i0 + int(r1)
            if cfg.refine_edges:
                s, e = _refine_edges(x, fs, i0, i1, s, e, f0, n_w, cfg)
            start, end = float(t[s]), float(t[e])
            intervals.append(
                RepetitiveInterval(
                    start=start,
                    end=end,
                    frequency_hz=f0,
                    cycles=f0 * (end - start),
                    phase_index=ph,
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
