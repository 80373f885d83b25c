"""Grasp and release breakpoints, and the phases of an N-task (analysis.md §2).

The hand moves fast and open during approach and depart, slows while the fingers close on the
object (grasp) and opens again at release. The rules of analysis.md §2 are implemented as a
small state machine over events found in the profiles; every threshold is a named field of
:class:`SegmentationConfig`.

Signals. The fingertip area is smoothed (Savitzky–Golay, ``area_smoothing_s``) and its
logarithmic rate r(t) = d(log A)/dt is taken: r is scale free, so one threshold fits a pinch and
a power grasp alike. *Closing runs* are stretches with r < −``run_rate_threshold``, *opening
runs* stretches with r > +``run_rate_threshold`` (runs closer than ``run_merge_gap_s`` merged).

Episodes (rule 1). Peaks of R = A·v with prominence >= ``episode_prominence``·max R, at least
``episode_min_separation_s`` apart. R is large when the hand moves *open*, i.e. during approach
and depart; these peaks are the movements that end a manipulation.

Grasp (rule 2). Scanning forward while no object is held, a closing run is a grasp when
(a) the area at its end is at least ``grasp_area_drop`` below the largest area since the last
release (the preshape peak), and (b) the hand stops, v <= ``stop_speed_fraction``·(the
approach's largest speed), no later than ``arrival_window_s`` after the fingers stop closing.
The grasp time is the later of the end of closing (the rate falls back below
``edge_rate_fraction`` of the run's peak rate) and the hand's arrival (v <=
``arrival_speed_fraction`` of the approach's largest speed, or above the noise floor).

Release (rule 3). While an object is held, the first episode whose onset finds the hand open
(mean area over ``depart_probe_s`` after the onset >= (1 + ``release_area_rise``) times the area
held just after the grasp) is the depart; the release is the onset of the last opening run
before it that lifts the area that high. An episode that starts with the hand still closed is a
transport. With no depart, the object is released only if the area rises and stays up to the end
of the recording; otherwise the recording ends with the object held (release None, warning).

Rule 5. A grasp whose manipulation is shorter than ``min_phase_s`` or, with
``require_transport``, during which the hand travels less than ``transport_min_travel_m``, is
not a grasp (fingers relaxing at rest look like one); an
approach with no grasp is merged into the next pregrasp; a pregrasp shorter than ``min_phase_s``
merges the two subtasks around it (a regrip).

Grasp frame. The frame of least finger motion in ``grasp_frame_window_s`` after the grasp
breakpoint (but before the release) [ours]; the finger motion comes from
:class:`grasptrace.profiles.Profiles` (rate of change of the fingertip distances), or, when not
given, from the area rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import find_peaks, savgol_filter

from grasptrace.errors import GrasptraceError
from grasptrace.profiles import Profiles, check_uniform_timeline, savgol_window

__all__ = [
    "SegmentationError",
    "SegmentationConfig",
    "Subtask",
    "Segmentation",
    "segment",
    "segment_arrays",
]


class SegmentationError(GrasptraceError):
    """The inputs of the segmentation are malformed."""


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of the breakpoint rules (analysis.md §2).

    Attributes
    ----------
    episode_prominence : float
        Rule 1: prominence of an R peak, as a fraction of max R.
    episode_min_separation_s : float
        Rule 1: least time between two R peaks, s.
    stop_speed_fraction : float
        Rule 2: the hand is stopped when v <= this fraction of the approach's largest speed.
        Also the fraction of an episode's peak speed that defines its onset.
    grasp_area_drop : float
        Rule 2: the area at the grasp is at least this fraction below the preshape peak.
    release_area_rise : float
        Rule 3: the area rises by at least this fraction above the held area at release.
    min_phase_s : float
        Rule 5: shorter manipulation or pregrasp phases are dropped or merged, s.
    grasp_frame_window_s : float
        The grasp frame is the frame of least finger motion in this time after the grasp, s.
    area_smoothing_s : float
        [ours] Savitzky–Golay window of the area and its rate, s.
    run_rate_threshold : float
        [ours] |d(log A)/dt| above which the fingers are closing or opening, 1/s.
    run_merge_gap_s : float
        [ours] closing (opening) runs separated by less are merged, s.
    min_run_change : float
        [ours] runs changing log A by less are noise and ignored.
    edge_rate_fraction : float
        [ours] the end of closing / onset of opening is where |d(log A)/dt| falls below this
        fraction of the run's peak rate.
    arrival_speed_fraction : float
        [ours] the hand has arrived when v <= this fraction of the approach's largest speed.
    arrival_noise_factor : float
        [ours] ... or <= this factor times the speed noise floor, whichever is larger.
    noise_floor_percentile : float
        [ours] the speed noise floor is this percentile of v, %.
    arrival_window_s : float
        [ours] the hand must stop at most this long after the fingers stop closing, s.
    depart_probe_s : float
        [ours] duration after an episode's onset over which the hand's opening is judged, s.
    hold_reference_s : float
        [ours] duration after the grasp over which the held area is measured, s.
    require_transport : bool
        [ours] a manipulation must contain a hand movement (a transport).
    transport_min_travel_m : float
        [ours] ... of at least this path length, m; the path length counts only the speed in
        excess of ``arrival_noise_factor`` times the speed noise floor.
    """

    episode_prominence: float = 0.15
    episode_min_separation_s: float = 1.0
    stop_speed_fraction: float = 0.25
    grasp_area_drop: float = 0.15
    release_area_rise: float = 0.10
    min_phase_s: float = 0.3
    grasp_frame_window_s: float = 1.0
    area_smoothing_s: float = 0.3
    run_rate_threshold: float = 0.2
    run_merge_gap_s: float = 0.2
    min_run_change: float = 0.05
    edge_rate_fraction: float = 0.1
    arrival_speed_fraction: float = 0.1
    arrival_noise_factor: float = 2.0
    noise_floor_percentile: float = 10.0
    arrival_window_s: float = 0.5
    depart_probe_s: float = 0.3
    hold_reference_s: float = 0.3
    require_transport: bool = True
    transport_min_travel_m: float = 0.05

    def __post_init__(self) -> None:
        for name in (
            "episode_prominence",
            "stop_speed_fraction",
            "grasp_area_drop",
            "edge_rate_fraction",
            "arrival_speed_fraction",
        ):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise SegmentationError(
                    f"SegmentationConfig.{name} must be in (0, 1), found {value}"
                )
        for name in (
            "episode_min_separation_s",
            "release_area_rise",
            "min_phase_s",
            "grasp_frame_window_s",
            "area_smoothing_s",
            "run_rate_threshold",
            "depart_probe_s",
            "hold_reference_s",
            "transport_min_travel_m",
        ):
            value = getattr(self, name)
            if not value > 0.0:
                raise SegmentationError(f"SegmentationConfig.{name} must be > 0, found {value}")


@dataclass(frozen=True)
class Subtask:
    """One subtask: pregrasp, grasp, manipulation, release (and depart for the last one).

    Attributes
    ----------
    index : int
        0-based subtask number.
    grasp_index : int
        Frame of the grasp breakpoint.
    release_index : int or None
        Frame of the release breakpoint; None when the recording ends with the object held.
    grasp_time : float
        s.
    release_time : float or None
        s.
    pregrasp : tuple of float
        (t0, t1), s: from the previous release (or the start) to the grasp.
    manipulation : tuple of float
        (t0, t1), s: from the grasp to the release (or the end of the recording).
    depart : tuple of float or None
        (t0, t1), s: after the last release; None for other subtasks or when still held.
    grasp_frame_index : int
        The frame used by Pass 2 (least finger motion shortly after the grasp).
    """

    index: int
    grasp_index: int
    release_index: int | None
    grasp_time: float
    release_time: float | None
    pregrasp: tuple[float, float]
    manipulation: tuple[float, float]
    depart: tuple[float, float] | None
    grasp_frame_index: int


@dataclass(frozen=True)
class Segmentation:
    """Result of the segmentation.

    Attributes
    ----------
    subtasks : tuple of Subtask
    episode_indices : (m,) int
        Frames of the R peaks (candidate transport episodes, rule 1); empty without speed.
    area_smoothed : (n,) float
        The smoothed area used by the rules, m².
    warnings : tuple of str
    """

    subtasks: tuple[Subtask, ...]
    episode_indices: np.ndarray
    area_smoothed: np.ndarray
    warnings: tuple[str, ...] = field(default=())

    @property
    def n(self) -> int:
        """Number of subtasks (the N of the N-task)."""
        return len(self.subtasks)


def _runs(mask: np.ndarray, merge_gap: int) -> np.ndarray:
    """Start/end (inclusive) indices of True runs, merging runs separated by < merge_gap."""
    m = np.concatenate(([False], mask, [False]))
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    if starts.size > 1:
        keep = np.concatenate(([True], (starts[1:] - ends[:-1] - 1) >= merge_gap))
        ends = np.maximum.reduceat(ends, np.flatnonzero(keep))
        starts = starts[keep]
    return np.stack([starts, ends], axis=1) if starts.size else np.zeros((0, 2), dtype=int)


class _Signals:
    """Precomputed signals and run tables shared by the rules."""

    def __init__(self, t, area, speed, finger_motion, cfg: SegmentationConfig, dt: float):
        self.t = t
        self.n = t.size
        self.dt = dt
        self.cfg = cfg
        rate = 1.0 / dt
        w = savgol_window(rate, cfg.area_smoothing_s, 2, 0.0)
        floor = max(float(np.max(area)) * 1e-6, 1e-12)
        if w and self.n >= w:
            a_s = savgol_filter(area, w, 2, mode="interp")
            da = savgol_filter(area, w, 2, deriv=1, delta=dt, mode="interp")
        else:
            a_s = area.copy()
            da = np.gradient(area, dt)
        self.area = np.maximum(a_s, floor)
        self.r = da / self.area  # d(log A)/dt, 1/s
        self.speed = speed
        self.finger_motion = finger_motion
        gap = max(int(round(cfg.run_merge_gap_s / dt)), 1)
        la = np.log(self.area)
        close = _runs(self.r < -cfg.run_rate_threshold, gap)
        open_ = _runs(self.r > cfg.run_rate_threshold, gap)
        if close.size:
            close = close[(la[close[:, 0]] - la[close[:, 1]]) >= cfg.min_run_change]
        if open_.size:
            open_ = open_[(la[open_[:, 1]] - la[open_[:, 0]]) >= cfg.min_run_change]
        self.close_runs = close
        self.open_runs = open_
        self.episodes = np.zeros(0, dtype=int)
        self.v_floor = 0.0
        if speed is not None:
            R = self.area * speed
            rmax = float(np.max(R))
            if rmax > 0.0:
                dist = max(int(round(cfg.episode_min_separation_s / dt)), 1)
                self.episodes, _ = find_peaks(
                    R, prominence=cfg.episode_prominence * rmax, distance=dist
                )
            # Speed noise floor: a low percentile of v (the hand is still for part of a task).
            self.v_floor = float(np.percentile(speed, cfg.noise_floor_percentile))

    def closure_end(self, run: np.ndarray) -> int:
        s, e = int(run[0]), int(run[1])
        seg = self.r[s : e + 1]
        peak = float(seg.min())
        strong = s + int(np.flatnonzero(seg <= 0.5 * peak)[-1])
        after = self.r[strong:] >= self.cfg.edge_rate_fraction * peak
        k = int(np.argmax(after)) if after.any() else self.n - 1 - strong
        return strong + k

    def opening_onset(self, run: np.ndarray) -> int:
        s, e = int(run[0]), int(run[1])
        seg = self.r[s : e + 1]
        peak = float(seg.max())
        strong = s + int(np.flatnonzero(seg >= 0.5 * peak)[0])
        before = self.r[: strong + 1] <= self.cfg.edge_rate_fraction * peak
        idx = np.flatnonzero(before)
        return int(idx[-1]) if idx.size else 0


def _grasp_candidate(sig: _Signals, i_from: int, run: np.ndarray) -> int | None:
    """Grasp frame of a closing run (rules 2a, 2b), or None when the run is no grasp."""
    cfg = sig.cfg
    i_end = sig.closure_end(run)
    if i_end <= i_from:
        return None
    a_peak = float(sig.area[i_from : int(run[1]) + 1].max())
    if sig.area[i_end] > (1.0 - cfg.grasp_area_drop) * a_peak:
        return None
    if sig.speed is None:
        return i_end
    v = sig.speed
    seg = v[i_from : i_end + 1]
    k_peak = i_from + int(np.argmax(seg))
    v_ref = float(seg.max())
    if v_ref <= 0.0:
        return i_end
    after = v[k_peak:]
    stopped = np.flatnonzero(after <= cfg.stop_speed_fraction * v_ref)
    if not stopped.size:
        return None
    i_stop = k_peak + int(stopped[0])
    if sig.t[i_stop] > sig.t[i_end] + cfg.arrival_window_s:
        return None
    thr = max(cfg.arrival_speed_fraction * v_ref, cfg.arrival_noise_factor * sig.v_floor)
    thr = min(thr, cfg.stop_speed_fraction * v_ref)
    arrived = np.flatnonzero(after <= thr)
    i_arr = k_peak + int(arrived[0]) if arrived.size else i_stop
    # The arrival counts only if it comes soon after the fingers closed (else noise holds v up).
    limit = i_end + int(round(cfg.arrival_window_s / sig.dt))
    i_grasp = max(i_end, min(i_arr, limit))
    if v[i_grasp] > cfg.stop_speed_fraction * v_ref:
        return None  # the hand is moving again (or not yet stopped) when the fingers close
    return i_grasp


def _held_level(sig: _Signals, i_g: int) -> float:
    k = max(int(round(sig.cfg.hold_reference_s / sig.dt)), 1)
    return float(np.median(sig.area[i_g : i_g + k + 1]))


def _find_release(sig: _Signals, i_g: int) -> int | None:
    """Release frame after grasp ``i_g`` (rule 3), or None when the object stays held.

    The returned frame may lie less than ``min_phase_s`` after the grasp (the fingers opened
    at once): the caller then rejects the grasp.
    """
    cfg = sig.cfg
    a_hold = _held_level(sig, i_g)
    level = (1.0 + cfg.release_area_rise) * a_hold
    i_min = i_g + max(int(round(cfg.min_phase_s / sig.dt)), 1)
    probe = max(int(round(cfg.depart_probe_s / sig.dt)), 1)
    runs = sig.open_runs
    runs = runs[runs[:, 1] > i_g]
    if sig.speed is not None:
        v = sig.speed
        for p in sig.episodes[sig.episodes > i_g]:
            p = int(p)
            below = np.flatnonzero(v[i_g : p + 1] <= cfg.stop_speed_fraction * v[p])
            i_on = i_g + int(below[-1]) if below.size else i_g
            if i_on + probe < i_min:
                i_on = i_min - probe
            if sig.area[i_on : i_on + probe + 1].mean() < level:
                continue  # the hand is still closed: a transport
            i_lim = i_on + probe
            cand = runs[runs[:, 0] <= i_lim]
            for run in cand[::-1]:
                top = float(sig.area[max(int(run[0]), i_g) : i_lim + 1].max())
                if top >= level:
                    return max(sig.opening_onset(run), i_g)
            # No clean opening run: the last frame still near the held area.
            near = np.flatnonzero(sig.area[i_g : i_lim + 1] <= 0.5 * (a_hold + level))
            return i_g + int(near[-1]) if near.size else i_g
    if sig.speed is None:
        # Area only: the first opening that lifts the area to the level before the fingers
        # close again (screwing-like oscillations above the level are taken as a release).
        closes = sig.close_runs[:, 0]
        for run in runs:
            nxt = closes[closes > run[1]]
            stop = int(nxt[0]) if nxt.size else sig.n - 1
            if float(sig.area[int(run[0]) : stop + 1].max()) >= level:
                return max(sig.opening_onset(run), i_g)
        return None
    # No depart: released only if the area rises and stays up to the end.
    for run in runs[::-1]:
        tail = sig.area[int(run[1]) :]
        if tail.size and tail.min() >= 0.5 * (a_hold + level) and tail.max() >= level:
            return max(sig.opening_onset(run), i_g)
    return None


def _grasp_frame(sig: _Signals, i_g: int, i_r: int | None) -> int:
    k = int(round(sig.cfg.grasp_frame_window_s / sig.dt))
    hi = min(i_g + k, sig.n - 1 if i_r is None else i_r)
    motion = sig.finger_motion if sig.finger_motion is not None else np.abs(sig.r)
    return i_g + int(np.argmin(motion[i_g : hi + 1]))


def segment_arrays(
    t: np.ndarray,
    area: np.ndarray,
    speed: np.ndarray | None = None,
    finger_motion: np.ndarray | None = None,
    config: SegmentationConfig = SegmentationConfig(),
) -> Segmentation:
    """Segment a task from its motion profiles given as arrays.

    Parameters
    ----------
    t : (n,) float
        Uniform timeline, s.
    area : (n,) float
        Fingertip polygon area, m² (finite, >= 0).
    speed : (n,) float or None
        Hand speed, m/s. Without it only the area is used (less reliable, with a warning).
    finger_motion : (n,) float or None
        Finger articulation rate (see :class:`grasptrace.profiles.Profiles`), for the grasp
        frame; without it the area rate is used.
    config : SegmentationConfig

    Returns
    -------
    Segmentation

    Raises
    ------
    SegmentationError
        On wrong shapes, non-finite values or a non-uniform timeline.
    """
    t = np.asarray(t, dtype=float)
    try:
        dt = check_uniform_timeline(t)
    except GrasptraceError as exc:
        raise SegmentationError(str(exc)) from exc
    n = t.size
    arrays = {"area": area, "speed": speed, "finger_motion": finger_motion}
    clean = {}
    for name, x in arrays.items():
        if x is None:
            clean[name] = None
            continue
        x = np.asarray(x, dtype=float)
        if x.shape != (n,):
            raise SegmentationError(f"{name} must have shape ({n},), found {x.shape}")
        if not np.all(np.isfinite(x)):
            raise SegmentationError(
                f"{name} must be finite, found {int(np.sum(~np.isfinite(x)))} non-finite values"
            )
        clean[name] = x
    warnings: list[str] = []
    if clean["speed"] is None:
        warnings.append(
            "no hand speed (wrist-local input): grasps and releases are found from the "
            "fingertip area alone, without the stop and depart rules"
        )
    sig = _Signals(t, clean["area"], clean["speed"], clean["finger_motion"], config, dt)

    pairs: list[list[int | None]] = []
    i_from = 0  # last release (or start): the pregrasp begins here
    runs = sig.close_runs
    j = 0
    n_rejected = 0
    while j < len(runs):
        run = runs[j]
        j += 1
        if run[1] <= i_from:
            continue
        i_g = _grasp_candidate(sig, i_from, run)
        if i_g is None:
            continue
        i_r = _find_release(sig, i_g)
        i_end = sig.n - 1 if i_r is None else i_r
        if (t[i_end] - t[i_g]) < config.min_phase_s and i_r is not None:
            n_rejected += 1
            continue
        if config.require_transport and sig.speed is not None:
            excess = sig.speed[i_g : i_end + 1] - config.arrival_noise_factor * sig.v_floor
            travel = float(np.sum(np.maximum(excess, 0.0))) * dt
            if travel < config.transport_min_travel_m:
                n_rejected += 1
                continue
        pairs.append([i_g, i_r])
        if i_r is None:
            break
        i_from = i_r
        # Continue with the closing runs that end after the release.
        while j < len(runs) and runs[j][1] <= i_r:
            j += 1

    if n_rejected:
        warnings.append(
            f"{n_rejected} finger closure(s) were not taken as grasps: the hand did not move "
            f"while closed, or the hold lasted less than {config.min_phase_s} s"
        )
    # Rule 5: a pregrasp shorter than min_phase_s is a regrip: merge the two subtasks.
    merged: list[list[int | None]] = []
    for g, r in pairs:
        if merged and merged[-1][1] is not None and (t[g] - t[merged[-1][1]]) < config.min_phase_s:
            warnings.append(
                f"release at {t[merged[-1][1]]:.2f} s and grasp at {t[g]:.2f} s are less than "
                f"{config.min_phase_s} s apart: taken as a regrip within one subtask"
            )
            merged[-1][1] = r
        else:
            merged.append([g, r])

    if not merged:
        warnings.append(
            "no grasp found: the fingers never closed on an object while the hand stopped"
        )
    subtasks = []
    for k, (g, r) in enumerate(merged):
        start = t[0] if k == 0 else t[merged[k - 1][1]]
        last = k == len(merged) - 1
        if r is None:
            warnings.append(
                f"subtask {k}: the recording ends with the object still held (grasp at "
                f"{t[g]:.2f} s); no release"
            )
        subtasks.append(
            Subtask(
                index=k,
                grasp_index=int(g),
                release_index=None if r is None else int(r),
                grasp_time=float(t[g]),
                release_time=None if r is None else float(t[r]),
                pregrasp=(float(start), float(t[g])),
                manipulation=(float(t[g]), float(t[-1] if r is None else t[r])),
                depart=(float(t[r]), float(t[-1])) if (last and r is not None) else None,
                grasp_frame_index=_grasp_frame(sig, int(g), r),
            )
        )
    return Segmentation(
        subtasks=tuple(subtasks),
        episode_indices=sig.episodes.astype(int),
        area_smoothed=sig.area,
        warnings=tuple(warnings),
    )


def segment(profiles: Profiles, config: SegmentationConfig = SegmentationConfig()) -> Segmentation:
    """Segment a task into subtasks from its motion profiles.

    Parameters
    ----------
    profiles : Profiles
        From :func:`grasptrace.profiles.compute_profiles`.
    config : SegmentationConfig

    Returns
    -------
    Segmentation
        Its warnings include those of ``profiles``.
    """
    seg = segment_arrays(
        profiles.t, profiles.area, profiles.speed, profiles.finger_motion, config=config
    )
    return Segmentation(
        subtasks=seg.subtasks,
        episode_indices=seg.episode_indices,
        area_smoothed=seg.area_smoothed,
        warnings=tuple(profiles.warnings) + seg.warnings,
    )
