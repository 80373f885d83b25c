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
and depart. They are reported (``Segmentation.episode_indices``); the rules below use the hand's
travelled path (speed above the noise floor, integrated) to tell approaches, departures and
transports apart.

Grasp (rule 2). Scanning forward while no object is held, a closing run is a grasp when
(a) the area at its end is at least ``grasp_area_drop`` below the largest area since the last
release (the preshape peak) and the run itself lowers it by ``closure_min_drop`` (a closing
hand, not the ripple of a tracker's jitter), and (b) the hand stops, v <=
``stop_speed_fraction``·(the approach's largest speed) or within ``arrival_noise_factor`` times
the speed noise floor (judged over ``stop_window_s``), no later than ``arrival_window_s`` after
the fingers stop closing.
The grasp time is the later of the end of closing (the rate falls back below
``edge_rate_fraction`` of the run's peak rate) and the hand's arrival (v <=
``arrival_speed_fraction`` of the approach's largest speed, or above the noise floor).

After a release, a closure is a grasp only when it completes an approach: at least
``approach_open_fraction`` of the path of the last movement before the closure's onset precedes
that onset, and the movement is at least ``approach_min_travel_m`` long (the grip closes late in
a reach; fingers relaxing as the hand departs close throughout it; a regrasp in place still
lifts the hand and brings it back). docs/architecture.md says what each rule stands for.

Hold and release (rule 3). While an object is held the fingers rest on it: the area closes no
further (more than ``hold_max_closing`` below the held area means the "grasp" was a pause of
relaxing fingers). The first opening that lifts the area ``release_area_rise`` above the held
area (both relative to at least ``area_reference_fraction`` of the preshape peak) is examined:
the hand travelling more than ``release_max_travel_m`` from its onset until the area reaches
the release level makes it a reach's preshape
(the closure before it was no grasp); the hand then departing at least ``depart_min_travel_m``
before the fingers close back (or the fingers staying open to the end) makes it the release,
at its onset (refined on the area rate smoothed over ``onset_smoothing_s``); otherwise it is a
regrip within the manipulation (the return of a screwing stroke). No transport is needed: a
grasp may manipulate in place. A closure with no release is held to the end of the recording
only when the hand carries it at least ``transport_min_travel_m`` (else: the hand at rest).

Releases and grasps the fingers do not place (issue 15). A hold whose fingers contradict it
only once the hand is on its way (a "preshape" or a "drift") was let go where the hand left the
place it had carried the closure to (at least ``transport_min_travel_m``) and set it down (a
rest, left by at least ``depart_min_travel_m``): a grip slid off unchanged. An opening at a later
rest is such a release only when the hand rose ``slide_min_rise_m`` above that place (the
height profile). An opening during a movement that carried the closure without setting it down
is a release on the move. When the hand does not stop at a closure, it is a grasp on the move if
the hand slowed to ``pass_speed_fraction`` of the approach's speed, the closure ends an approach
and the hand carries the object on.

Without hand speed (wrist-local keypoints) there are no breakpoints and no subtasks, with a
warning; ``area_only`` (opt-in) finds them from the area alone.

Rule 5. A manipulation shorter than ``min_manipulation_s`` (default 0: a squeeze held for a
moment is a grasp) is dropped; with ``require_transport`` (opt-in) so is one without a
transport; an approach with no grasp is merged into the next pregrasp; a pregrasp shorter than
``min_phase_s`` merges the two subtasks around it (a regrip).

Grasp frame. The frame of least finger motion in ``grasp_frame_window_s`` after the grasp
breakpoint (but before the release) [ours]; the finger motion comes from
:class:`grasptrace.profiles.Profiles` (rate of change of the fingertip distances), or, when not
given, from the area rate.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import find_peaks, savgol_filter

from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.profiles import Profiles, check_uniform_timeline, savgol_window

__all__ = [
    "SegmentationError",
    "SegmentationConfig",
    "Subtask",
    "Segmentation",
    "segment",
    "segment_arrays",
    "add_subtasks",
    "true_runs",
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
        The grasp frame is the frame of least finger motion in this time after the grasp, s...
    grasp_frame_max_travel_m : float
        [ours] ... before the hand has travelled this far from where it grasped, m: Pass 2
        sets the hand against the object where it stood, so the frame must come before the
        lift (within the window the object may already be on its way).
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
    onset_smoothing_s : float
        [ours] the release edge is refined on the area rate smoothed over this shorter
        window, s (the rate smoothed over ``area_smoothing_s`` rises half a window early).
    approach_open_fraction : float
        [ours] after a release, a grasp completes an approach: at least this fraction of the
        path of the movement that ends at the grasp precedes the closure (the grip closes
        late in a reach). Fingers relaxing as the hand departs close throughout its movement.
    approach_min_travel_m : float
        [ours] ... and the hand travels at least this far in that movement, m: a new grasp
        after a release needs the hand to have gone somewhere (even a regrasp in place lifts
        the hand a few cm and brings it back); without it a wiggle of the fingers (sensor
        noise) after a release would read as a grasp.
    closure_min_drop : float
        [ours] the closing run of a grasp lowers the area by at least this fraction of the
        area just before it (a hand closing onto an object; the jitter of a still hand's
        tracked fingertips only ripples the area, by up to ~13 % on the 25-30 Hz keypoint
        recordings of the tuning seeds). The pillow recording's squeezes close by 15-20 %
        within their runs (0.2 loses one of its 21 grasps).
    stop_window_s : float
        [ours] the hand has stopped at the grasp when its least speed within this window
        around the grasp frame is below the stop speed: a tracker's frame-to-frame jitter
        makes a still hand read as moving on single frames, and a hand that grasps without
        pausing is still only for a moment.
    hold_reference_s : float
        [ours] duration after the grasp over which the held area is measured, s.
    hold_max_closing : float
        [ours] while an object is held the fingers rest on it and close no further: an area
        falling more than this fraction below the held area before the release means the
        "grasp" was a pause of fingers relaxing toward rest, not a hold.
    area_reference_fraction : float
        [ours] the release rise (``release_area_rise``) and the closing tolerance
        (``hold_max_closing``) are fractions of the held area, but of no less than this
        fraction of the preshape peak area: a tight grasp's fingertip polygon nearly
        collapses, and sensor noise alone changes a tiny area by 10 %.
    release_max_travel_m : float
        [ours] at a release the fingers let go while the hand is still at the object: from
        the opening's onset until the area first reaches the release level the hand travels
        at most this far, m (then it may withdraw, or run straight into the next reach while
        the fingers go on opening into its preshape). An opening that reaches the release
        level only with the hand already on its way is the preshape of a reach, and the
        closure before it was no grasp (fingers relaxing at a pause).
    preshape_min_rise : float
        [ours] an opening that reaches the release level only with the hand on its way is a
        reach's preshape when it lifts the area at least this fraction of the reference area
        above the held area (a preshape opens the hand wide); a smaller rise while the hand
        moves is the jitter of tracked fingertips or fingers shifting on a carried object:
        the object is still held.
    pass_speed_fraction : float
        [ours] a grasp on the move (a handover in passing): when the hand does not stop
        (rule 2b fails), a closure is still a grasp when the hand has slowed to at most this
        fraction of the approach's peak speed as the fingers stop closing, the closure ends
        an approach (``approach_open_fraction``) and the hand then carries the object at
        least ``transport_min_travel_m``: people slow down to take an object from another
        hand, but need not stop.
    slide_min_rise_m : float
        [ours] a release with no opening of the fingers: the hand carried the closure at
        least ``transport_min_travel_m``, came to rest (set the object down) and left that
        place by ``depart_min_travel_m`` before the fingers moved (see ``_by_the_hand``).
        When the fingers then opened at a later rest, that place was where the object was
        let go only if the hand had risen at least this far above it, m: a set-down object
        rests below the hand that slid up off it (a glass held in a power grasp), while a
        hand that paused in the air and then set the object down lower opens at the place.
    depart_min_travel_m : float
        [ours] after a release the hand departs: it travels at least this far before the
        fingers close back to the held area, m; an opening without such a departure is a
        regrip within the manipulation (e.g. the return of a screwing stroke).
    transport_min_travel_m : float
        [ours] a closure held to the end of the recording (no release) is a grasp only when
        the hand carries it at least this far, m (else it is the hand at rest). The path
        length counts only the speed in excess of ``arrival_noise_factor`` times the speed
        noise floor.
    require_transport : bool
        [ours] opt-in, default off: every manipulation must contain a transport of at least
        ``transport_min_travel_m`` (rejects in-place manipulation such as screwing).
    min_manipulation_s : float
        [ours] shorter manipulation phases are dropped, s. Default 0: a grasp is already a
        closure of the fingers with the hand stopped, followed by a release and a departure;
        a squeeze held for a moment is still a grasp.
    area_only : bool
        [ours] opt-in, default off: without hand speed (wrist-local keypoints) find grasps
        and releases from the fingertip area alone. Off: without speed there are no
        breakpoints and no subtasks (with a warning).
    """

    episode_prominence: float = 0.15
    episode_min_separation_s: float = 1.0
    stop_speed_fraction: float = 0.25
    grasp_area_drop: float = 0.15
    release_area_rise: float = 0.10
    min_phase_s: float = 0.3
    grasp_frame_window_s: float = 1.0
    grasp_frame_max_travel_m: float = 0.01
    area_smoothing_s: float = 0.3
    run_rate_threshold: float = 0.2
    run_merge_gap_s: float = 0.2
    min_run_change: float = 0.05
    edge_rate_fraction: float = 0.1
    arrival_speed_fraction: float = 0.1
    arrival_noise_factor: float = 2.0
    noise_floor_percentile: float = 10.0
    arrival_window_s: float = 0.5
    hold_reference_s: float = 0.3
    onset_smoothing_s: float = 0.15
    approach_open_fraction: float = 0.3
    approach_min_travel_m: float = 0.02
    closure_min_drop: float = 0.15
    stop_window_s: float = 0.2
    hold_max_closing: float = 0.25
    area_reference_fraction: float = 0.5
    release_max_travel_m: float = 0.008
    depart_min_travel_m: float = 0.03
    preshape_min_rise: float = 0.3
    slide_min_rise_m: float = 0.05
    pass_speed_fraction: float = 0.5
    transport_min_travel_m: float = 0.05
    require_transport: bool = False
    min_manipulation_s: float = 0.0
    area_only: bool = False

    def __post_init__(self) -> None:
        for name in (
            "episode_prominence",
            "stop_speed_fraction",
            "grasp_area_drop",
            "edge_rate_fraction",
            "arrival_speed_fraction",
            "hold_max_closing",
            "area_reference_fraction",
            "approach_open_fraction",
            "closure_min_drop",
            "pass_speed_fraction",
        ):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ConfigError(f"SegmentationConfig.{name} must be in (0, 1), found {value}")
        for name in (
            "episode_min_separation_s",
            "release_area_rise",
            "min_phase_s",
            "grasp_frame_window_s",
            "grasp_frame_max_travel_m",
            "area_smoothing_s",
            "run_rate_threshold",
            "hold_reference_s",
            "onset_smoothing_s",
            "release_max_travel_m",
            "depart_min_travel_m",
            "transport_min_travel_m",
            "approach_min_travel_m",
            "preshape_min_rise",
            "slide_min_rise_m",
            "stop_window_s",
        ):
            value = getattr(self, name)
            if not value > 0.0:
                raise ConfigError(f"SegmentationConfig.{name} must be > 0, found {value}")
        if not self.min_manipulation_s >= 0.0:
            raise ConfigError(
                f"SegmentationConfig.min_manipulation_s must be >= 0, found "
                f"{self.min_manipulation_s}"
            )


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
    found_by : {"fingers", "scene"}
        What showed the subtask: the fingers closing and opening (the rules here), or the
        range images showing an object moved that no grasp found explains
        (:func:`add_subtasks`, :mod:`grasptrace.moves`).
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
    found_by: str = "fingers"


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


def true_runs(mask: np.ndarray, merge_gap: int) -> np.ndarray:
    """Start/end (inclusive) indices of True runs, (m, 2) int, merging runs separated by
    fewer than ``merge_gap`` False frames."""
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

    def __init__(
        self, t, area, speed, finger_motion, cfg: SegmentationConfig, dt: float, height=None
    ):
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
        wf = savgol_window(rate, cfg.onset_smoothing_s, 2, 0.0)
        if wf and self.n >= wf:
            self.r_fine = savgol_filter(area, wf, 2, deriv=1, delta=dt, mode="interp") / self.area
        else:
            self.r_fine = np.gradient(area, dt) / self.area
        self.speed = speed
        self.height = height
        self.finger_motion = finger_motion
        gap = max(int(round(cfg.run_merge_gap_s / dt)), 1)
        la = np.log(self.area)
        close = true_runs(self.r < -cfg.run_rate_threshold, gap)
        open_ = true_runs(self.r > cfg.run_rate_threshold, gap)
        if close.size:
            close = close[(la[close[:, 0]] - la[close[:, 1]]) >= cfg.min_run_change]
        if open_.size:
            open_ = open_[(la[open_[:, 1]] - la[open_[:, 0]]) >= cfg.min_run_change]
        self.close_runs = close
        self.open_runs = open_
        self.episodes = np.zeros(0, dtype=int)
        self.v_floor = 0.0
        self.path = np.zeros(self.n)  # travelled path length (speed above the noise), m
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
            excess = np.maximum(speed - cfg.arrival_noise_factor * self.v_floor, 0.0)
            self.path = np.concatenate(([0.0], np.cumsum(0.5 * (excess[1:] + excess[:-1])) * dt))

    def closure_end(self, run: np.ndarray) -> int:
        s, e = int(run[0]), int(run[1])
        seg = self.r[s : e + 1]
        peak = float(seg.min())
        strong = s + int(np.flatnonzero(seg <= 0.5 * peak)[-1])
        after = self.r[strong:] >= self.cfg.edge_rate_fraction * peak
        k = int(np.argmax(after)) if after.any() else self.n - 1 - strong
        return strong + k

    def closure_onset(self, run: np.ndarray) -> int:
        """Where the fingers start closing: back from the run's strong part to where the
        closing rate falls below ``edge_rate_fraction`` of its peak (the run itself starts
        only once the rate exceeds ``run_rate_threshold``, late for a slow closure)."""
        s, e = int(run[0]), int(run[1])
        seg = self.r[s : e + 1]
        peak = float(seg.min())
        strong = s + int(np.flatnonzero(seg <= 0.5 * peak)[0])
        idx = np.flatnonzero(self.r[: strong + 1] >= self.cfg.edge_rate_fraction * peak)
        return int(idx[-1]) if idx.size else 0

    def opening_onset(self, run: np.ndarray) -> int:
        s, e = int(run[0]), int(run[1])
        seg = self.r[s : e + 1]
        peak = float(seg.max())
        strong = s + int(np.flatnonzero(seg >= 0.5 * peak)[0])
        before = self.r[: strong + 1] <= self.cfg.edge_rate_fraction * peak
        idx = np.flatnonzero(before)
        i0 = int(idx[-1]) if idx.size else 0
        # The rate smoothed over area_smoothing_s rises half a window before the area does:
        # refine on the rate smoothed over onset_smoothing_s, searching back from the
        # strong part (noise can only make the edge later, never earlier than i0).
        r = self.r_fine
        peak_f = float(r[s : e + 1].max())
        k = np.flatnonzero(r[i0 : strong + 1] <= self.cfg.edge_rate_fraction * peak_f)
        return i0 + int(k[-1]) if k.size else i0


def _closure_end_if_closing(sig: _Signals, i_from: int, run: np.ndarray) -> int | None:
    """End frame of a closing run that passes rule 2's closure tests, or None.

    The area must drop by ``grasp_area_drop`` from the peak since ``i_from`` and by
    ``closure_min_drop`` within the run itself: fingers closing onto an object close through a
    good part of their aperture within one movement, while sensor jitter (a video tracker's
    keypoints) only ripples the area of a still hand.
    """
    cfg = sig.cfg
    i_end = sig.closure_end(run)
    if i_end <= i_from:
        return None
    a_peak = float(sig.area[i_from : int(run[1]) + 1].max())
    if sig.area[i_end] > (1.0 - cfg.grasp_area_drop) * a_peak:
        return None
    s0 = max(int(run[0]) - int(round(cfg.run_merge_gap_s / sig.dt)), i_from)
    if sig.area[i_end] > (1.0 - cfg.closure_min_drop) * float(sig.area[s0 : i_end + 1].max()):
        return None
    return i_end


def _grasp_candidate(sig: _Signals, i_from: int, run: np.ndarray) -> int | None:
    """Grasp frame of a closing run (rules 2a, 2b), or None when the run is no grasp."""
    cfg = sig.cfg
    i_end = _closure_end_if_closing(sig, i_from, run)
    if i_end is None:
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
    # Stopped: slow relative to the approach, or within the sensor's speed noise (a hand that
    # was already at the object has no approach speed to compare with, and a 25-30 Hz
    # keypoint tracker's jitter alone reads as a few cm/s).
    v_stop = max(cfg.stop_speed_fraction * v_ref, cfg.arrival_noise_factor * sig.v_floor)
    stopped = np.flatnonzero(after <= v_stop)
    if not stopped.size:
        return None
    i_stop = k_peak + int(stopped[0])
    if sig.t[i_stop] > sig.t[i_end] + cfg.arrival_window_s:
        return None
    thr = max(cfg.arrival_speed_fraction * v_ref, cfg.arrival_noise_factor * sig.v_floor)
    thr = min(thr, v_stop)
    arrived = np.flatnonzero(after <= thr)
    i_arr = k_peak + int(arrived[0]) if arrived.size else i_stop
    # The arrival counts only if it comes soon after the fingers closed (else noise holds v up).
    limit = i_end + int(round(cfg.arrival_window_s / sig.dt))
    i_grasp = max(i_end, min(i_arr, limit))
    k = max(int(round(0.5 * cfg.stop_window_s / sig.dt)), 0)
    if float(v[max(i_grasp - k, 0) : i_grasp + k + 1].min()) > v_stop:
        return None  # the hand is moving again (or not yet stopped) when the fingers close
    return i_grasp


def _grasp_on_the_move(sig: _Signals, i_from: int, run: np.ndarray) -> int | None:
    """Grasp frame of a closing run taken with the hand not stopping, or None.

    A hand taking an object in passing (from the other hand, a handover on the move) slows
    down but need not stop: the closure itself is the evidence, with the hand slowed to at
    most ``pass_speed_fraction`` of the approach's peak speed when the fingers stop closing,
    the closure at the end of an approach (``_ends_an_approach``: fingers relaxing as a hand
    moves close throughout its movement), and (checked by the caller) the object carried on
    at least ``transport_min_travel_m``. The run must pass rule 2's closure tests.
    """
    cfg = sig.cfg
    i_end = _closure_end_if_closing(sig, i_from, run)
    if i_end is None:
        return None
    v_ref = float(sig.speed[i_from : i_end + 1].max())
    if not v_ref > 0.0 or sig.speed[i_end] > cfg.pass_speed_fraction * v_ref:
        return None
    if not _ends_an_approach(sig, i_from, run, i_end):
        return None
    return i_end


def _held_level(sig: _Signals, i_g: int) -> float:
    k = max(int(round(sig.cfg.hold_reference_s / sig.dt)), 1)
    return float(np.median(sig.area[i_g : i_g + k + 1]))


def _follow_hold(sig: _Signals, i_g: int, a_peak: float) -> tuple[str, int | None, int]:
    """Follow the hold that starts at grasp ``i_g`` to its release (rule 3).

    ``a_peak`` is the preshape peak area before the grasp, m². The release level and the
    closing tolerance are fractions of the held area, but of no less than
    ``area_reference_fraction`` of ``a_peak``: the fingertip polygon of a tight grasp nearly
    collapses, and sensor noise alone would change it by the spec's 10 %.

    Returns
    -------
    verdict : str
        "release" (a release was found), "held" (held to the end of the recording, with a
        transport), or the reason the closure is no grasp: "preshape" (the fingers opened
        during a long hand movement: a reach, so the closure was a pause of the relaxing hand),
        "drift" (the fingers kept closing after the "grasp": a relaxation, not a hold) or
        "rest" (closed to the end without a release and without a transport: the hand at
        rest).
    i_r : int or None
        The release frame ("release" only).
    i_next : int
        Frame after which the next grasp may be looked for (the end of the release's opening).
    """
    cfg = sig.cfg
    n = sig.n
    a_hold = _held_level(sig, i_g)
    a_ref = max(a_hold, cfg.area_reference_fraction * a_peak)
    level = a_hold + cfg.release_area_rise * a_ref
    floor = a_hold - cfg.hold_max_closing * a_ref
    path = sig.path
    runs = sig.open_runs
    runs = runs[runs[:, 1] > i_g]
    k_free = i_g  # frames up to here are inside the hold (regrips included)
    for run in runs:
        s, e = int(run[0]), int(run[1])
        if e <= k_free:
            continue
        lo = max(s, k_free)
        if float(sig.area[lo : e + 1].max()) < level:
            continue  # too small an opening: still held
        i_on = max(sig.opening_onset(run), k_free)
        if float(sig.area[i_g : i_on + 1].min()) < floor:
            i_drift = i_g + int(np.argmax(sig.area[i_g : i_on + 1] < floor))
            return _by_the_hand(sig, i_g, i_drift, "drift", None, i_on)
        # The hand's travel while the fingers open *enough to let go*: from the opening's
        # onset until the area first reaches the release level. A release may run straight
        # into the next reach, whose preshape keeps the fingers opening for most of it; only
        # the part of the opening before the object is free belongs to the release.
        i_lvl = lo + int(np.argmax(sig.area[lo : e + 1] >= level))
        i_lvl = max(i_lvl, i_on)
        if path[i_lvl] - path[i_on] > cfg.release_max_travel_m:
            if float(sig.area[lo : e + 1].max()) < a_hold + cfg.preshape_min_rise * a_ref:
                # A small rise while the hand moves: the jitter of tracked fingertips, or the
                # fingers shifting on the object during a transport; a reach's preshape opens
                # the hand wide. Still held.
                k_free = e
                continue
            return _by_the_hand(sig, i_g, i_on, "preshape", None, e)
        # Depart: the hand leaves before the fingers close back onto the object (the area
        # falls below the release level again after the opening's top). Fingers that stay
        # open to the end of the recording have let go (the recording ends in the depart).
        i_top = i_on + int(np.argmax(sig.area[i_on : e + 1]))
        back = np.flatnonzero(sig.area[i_top:] < level)
        if not back.size:
            return _by_the_hand(sig, i_g, i_on, "release", i_on, e)
        i_back = i_top + int(back[0])
        if path[i_back] - path[i_on] >= cfg.depart_min_travel_m:
            return _by_the_hand(sig, i_g, i_on, "release", i_on, e)
        k_free = i_back  # a regrip: the fingers closed again where they were (e.g. screwing)
    if float(sig.area[i_g:].min()) < floor:
        i_drift = i_g + int(np.argmax(sig.area[i_g:] < floor))
        return _by_the_hand(sig, i_g, i_drift, "drift", None, n - 1)
    if path[n - 1] - path[i_g] < cfg.transport_min_travel_m:
        return "rest", None, n - 1
    return "held", None, n - 1


def _by_the_hand(
    sig: _Signals, i_g: int, i_lim: int, verdict: str, i_r: int | None, i_next: int
) -> tuple[str, int | None, int]:
    """The release as the hand's motion shows it, when the fingers' evidence at ``i_lim`` (an
    opening, or a closing past the held area) began with the hand on its way.

    A hand lets go of an object it carried in one of two ways the fingertip area alone cannot
    place. (a) It set the object down and slid off it with the grip unchanged (a power grasp
    drawn up along a glass): the hand carried the closure at least
    ``transport_min_travel_m``, came to rest (the object set down: the speed at most rule 2's
    stop speed relative to the hold's peak speed), and then left that place by at least
    ``depart_min_travel_m`` before the fingers moved; their opening is the next reach's
    preshape, their closing the relaxing of an empty hand. The release ("placed") is where
    the hand leaves the place: the last frame of that rest at rule 2's arrival speed. (b) It
    opened on the move (a handover in passing): an opening that starts with the hand moving
    after it carried the closure at least ``transport_min_travel_m`` without setting it down
    is the release, at its onset ("on the move"), not a reach's preshape. Otherwise
    ``(verdict, i_r, i_next)`` is returned unchanged: an opening that starts at a rest is let
    go there, and a closure the hand never carried was no grasp.
    """
    cfg = sig.cfg
    v = sig.speed
    path = sig.path
    if i_lim - i_g < 2:
        return verdict, i_r, i_next
    seg = v[i_g : i_lim + 1]
    v_ref = float(seg.max())
    noise = cfg.arrival_noise_factor * sig.v_floor
    v_stop = max(cfg.stop_speed_fraction * v_ref, noise)
    carried = path[i_g : i_lim + 1] - path[i_g] >= cfg.transport_min_travel_m
    left = path[i_lim] - path[i_g : i_lim + 1] >= cfg.depart_min_travel_m
    rests = np.flatnonzero((seg <= v_stop) & carried & left)
    if verdict == "release" and rests.size:
        # The fingers opened at a rest after the hand had left a place: the place is where
        # it set the object down only if the hand then rose off it (a set-down object rests
        # below the hand that slid up off it); a hand that paused in the air and then set the
        # object down lower opens at the place, and that is the release.
        if sig.height is None:
            return verdict, i_r, i_next
        rose = sig.height[i_lim] - sig.height[i_g + rests] >= cfg.slide_min_rise_m
        rests = rests[rose]
    if rests.size:
        k = int(rests[-1])
        if sig.height is not None:
            # The place is where the hand came down to set the object on its support: the
            # lowest of the rests (a pause in the air, or the top of a slide, is higher).
            low = int(rests[np.argmin(sig.height[i_g + rests])])
            gaps = np.flatnonzero(np.diff(rests) > 1)
            ends = np.append(rests[gaps], rests[-1])
            k = int(ends[np.searchsorted(ends, low)])
        # Refine to the last frame of this rest that is still at the arrival speed.
        fast = np.flatnonzero(seg[: k + 1] > v_stop)
        k0 = int(fast[-1]) + 1 if fast.size else 0
        thr = min(max(cfg.arrival_speed_fraction * v_ref, noise), v_stop)
        arrived = k0 + np.flatnonzero(seg[k0 : k + 1] <= thr)
        k = int(arrived[-1]) if arrived.size else k
        return "placed", i_g + k, i_next
    if verdict == "preshape" and carried[-1]:
        return "on the move", i_lim, i_next
    return verdict, i_r, i_next


def _ends_an_approach(sig: _Signals, i_from: int, run: np.ndarray, i_g: int) -> bool:
    """Whether the closure ``run`` (grasp ``i_g``) completes an approach (after a release).

    A grasping hand closes late in its reach, after the maximum aperture, as it slows down
    onto the object: most of the movement that ends at the grasp happens before the fingers
    start closing. Fingers relaxing after a release close throughout the departure. The
    movement starts at the last frame before the closure where the hand was still (speed at
    most ``arrival_noise_factor`` times the noise floor: the path does not grow); at least
    ``approach_open_fraction`` of its path must precede the closure.
    """
    v = sig.speed
    c0 = max(sig.closure_onset(run), i_from)
    thr = sig.cfg.arrival_noise_factor * sig.v_floor
    # The movement is the last one before the closure's onset: a hand that arrived before
    # its fingers began to close (a slow, careful grasp) is still at the onset.
    moving = np.flatnonzero(v[i_from : c0 + 1] > thr)
    c_move = i_from + int(moving[-1]) if moving.size else c0
    still = np.flatnonzero(v[i_from : c_move + 1] <= thr)
    m0 = i_from + int(still[-1]) if still.size else i_from
    total = sig.path[i_g] - sig.path[m0]
    if total < sig.cfg.approach_min_travel_m:
        return False  # the hand did not move between the release and the closure
    return bool(sig.path[c0] - sig.path[m0] >= sig.cfg.approach_open_fraction * total)


def _release_area_only(sig: _Signals, i_g: int) -> tuple[int | None, int]:
    """Area-only mode: the first opening that lifts the area to the release level."""
    a_hold = _held_level(sig, i_g)
    level = (1.0 + sig.cfg.release_area_rise) * a_hold
    runs = sig.open_runs
    for run in runs[runs[:, 1] > i_g]:
        if float(sig.area[max(int(run[0]), i_g) : int(run[1]) + 1].max()) >= level:
            return max(sig.opening_onset(run), i_g), int(run[1])
    return None, sig.n - 1


def _grasp_frame(sig: _Signals, i_g: int, i_r: int | None) -> int:
    k = int(round(sig.cfg.grasp_frame_window_s / sig.dt))
    hi = min(i_g + k, sig.n - 1 if i_r is None else i_r)
    gone = np.flatnonzero(sig.path[i_g : hi + 1] - sig.path[i_g] > sig.cfg.grasp_frame_max_travel_m)
    if gone.size:
        hi = i_g + max(int(gone[0]) - 1, 0)
    motion = sig.finger_motion if sig.finger_motion is not None else np.abs(sig.r)
    return i_g + int(np.argmin(motion[i_g : hi + 1]))


def segment_arrays(
    t: np.ndarray,
    area: np.ndarray,
    speed: np.ndarray | None = None,
    finger_motion: np.ndarray | None = None,
    config: SegmentationConfig = SegmentationConfig(),
    *,
    height: np.ndarray | None = None,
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
    height : (n,) float or None
        Height of the hand (world z, up), m; without it a hand that slid up off an object
        it set down, its fingers opening only at the next reach, is released late.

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
    arrays = {"area": area, "speed": speed, "finger_motion": finger_motion, "height": height}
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
    sig = _Signals(
        t, clean["area"], clean["speed"], clean["finger_motion"], config, dt,
        height=clean["height"] if clean["speed"] is not None else None,
    )  # fmt: skip
    if clean["speed"] is None and not config.area_only:
        warnings.append(
            "no hand speed (wrist-local input): the hand's stops, transports and departures "
            "are unknown, so no grasp or release breakpoints are found and there are no "
            "subtasks (SegmentationConfig.area_only finds them from the fingertip area alone)"
        )
        return Segmentation(
            subtasks=(),
            episode_indices=sig.episodes.astype(int),
            area_smoothed=sig.area,
            warnings=tuple(warnings),
        )
    if clean["speed"] is None:
        warnings.append(
            "no hand speed (wrist-local input): grasps and releases are found from the "
            "fingertip area alone (area_only), without the stop, departure and transport rules"
        )

    pairs: list[list[int | None]] = []
    i_from = 0  # last release (or start): the pregrasp begins here
    runs = sig.close_runs
    j = 0
    rejected: dict[str, list[float]] = {}
    by_hand: dict[str, list[float]] = {}  # releases placed by the hand's motion
    while j < len(runs):
        run = runs[j]
        j += 1
        if run[1] <= i_from:
            continue
        i_g = _grasp_candidate(sig, i_from, run)
        passing = False
        if i_g is None and sig.speed is not None:
            i_g = _grasp_on_the_move(sig, i_from, run)
            passing = i_g is not None
        if i_g is None:
            continue
        a_peak = float(sig.area[i_from : int(run[1]) + 1].max())
        if sig.speed is not None and pairs and not _ends_an_approach(sig, i_from, run, i_g):
            rejected.setdefault("no approach", []).append(float(t[i_g]))
            continue
        if sig.speed is None:
            i_r, i_next = _release_area_only(sig, i_g)
            verdict = "release" if i_r is not None else "held"
        else:
            verdict, i_r, i_next = _follow_hold(sig, i_g, a_peak)
        if verdict in ("placed", "on the move"):
            by_hand.setdefault(verdict, []).append(float(t[i_r]))
            verdict = "release"
        i_end = sig.n - 1 if i_r is None else i_r
        if verdict in ("release", "held"):
            if (t[i_end] - t[i_g]) < config.min_manipulation_s:
                verdict = "short"
            elif (config.require_transport or passing) and sig.speed is not None:
                # A grasp on the move is seen by the object moving on with the hand.
                if sig.path[i_end] - sig.path[i_g] < config.transport_min_travel_m:
                    verdict = "no transport"
        if verdict not in ("release", "held"):
            rejected.setdefault(verdict, []).append(float(t[i_g]))
            # Go on after the closure's run; a "preshape" also skips what it opened.
            if verdict == "preshape":
                while j < len(runs) and runs[j][1] <= i_next and runs[j][0] < i_next:
                    j += 1
            continue
        if passing:
            by_hand.setdefault("grasp on the move", []).append(float(t[i_g]))
        pairs.append([i_g, i_r])
        if i_r is None:
            break
        i_from = i_r
        # Continue with the closing runs that end after the release's opening.
        while j < len(runs) and runs[j][1] <= i_next:
            j += 1

    reasons = {
        "no approach": "the fingers closed throughout the hand's movement, not at the end of an "
        "approach (relaxing as the hand departs)",
        "drift": "the fingers kept closing afterwards (relaxing toward rest, not holding)",
        "preshape": "the fingers then opened during a long hand movement (a reach's preshape)",
        "rest": "held to the end without a release or a transport (the hand at rest)",
        "short": f"the hold lasted less than min_manipulation_s = {config.min_manipulation_s} s",
        "no transport": "the hand did not carry it (require_transport)",
    }
    how = {
        "placed": "the fingers moved only after the hand had left the place where it set the "
        "object down (the grip slid off unchanged): the release is where the hand left",
        "on the move": "the fingers opened with the hand still moving after it carried the "
        "object (let go in passing, e.g. a handover)",
        "grasp on the move": "the fingers closed with the hand slowing but not stopping at "
        "the end of its approach, then carried the object on (taken in passing, e.g. a "
        "handover)",
    }
    for why, times in by_hand.items():
        what = "grasp(s)" if why.startswith("grasp") else "release(s)"
        warnings.append(
            f"{len(times)} {what} at {', '.join(f'{x:.2f}' for x in times)} s: {how[why]}"
        )
    for why, times in rejected.items():
        warnings.append(
            f"{len(times)} finger closure(s) with the hand stopped were not taken as grasps "
            f"(at {', '.join(f'{x:.2f}' for x in times)} s): {reasons[why]}"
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
    for k, (g, r) in enumerate(merged):
        if r is None:
            warnings.append(
                f"subtask {k}: the recording ends with the object still held (grasp at "
                f"{t[g]:.2f} s); no release"
            )
    return Segmentation(
        subtasks=_subtasks(sig, merged),
        episode_indices=sig.episodes.astype(int),
        area_smoothed=sig.area,
        warnings=tuple(warnings),
    )


def _subtasks(sig: _Signals, pairs, scene: frozenset = frozenset()) -> tuple[Subtask, ...]:
    """The subtasks of (grasp, release) frame pairs in time order, their phases between;
    those whose grasp frame is in ``scene`` were found by the scene."""
    t = sig.t
    out = []
    for k, (g, r) in enumerate(pairs):
        start = t[0] if k == 0 else t[pairs[k - 1][1]]
        last = k == len(pairs) - 1
        out.append(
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
                found_by="scene" if g in scene else "fingers",
            )
        )
    return tuple(out)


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
        profiles.t, profiles.area, profiles.speed, profiles.finger_motion, config=config,
        height=profiles.height,
    )  # fmt: skip
    return Segmentation(
        subtasks=seg.subtasks,
        episode_indices=seg.episode_indices,
        area_smoothed=seg.area_smoothed,
        warnings=tuple(profiles.warnings) + seg.warnings,
    )


def add_subtasks(
    profiles: Profiles,
    seg: Segmentation,
    pairs,
    *,
    config: SegmentationConfig = SegmentationConfig(),
    warnings: tuple[str, ...] = (),
) -> Segmentation:
    """``seg`` with more subtasks, given as (grasp, release) frames, numbered in time order.

    Parameters
    ----------
    profiles : Profiles
        The profiles ``seg`` was found on.
    seg : Segmentation
    pairs : sequence of (int, int)
        Grasp and release frames of the subtasks to add (e.g. the moves the range images
        show, :func:`grasptrace.moves.scene_moves`); none may overlap a subtask of ``seg``.
    config : SegmentationConfig
        As for ``seg`` (the grasp frame's rule).
    warnings : tuple of str
        Appended to ``seg``'s.

    Returns
    -------
    Segmentation

    Raises
    ------
    SegmentationError
        On frames outside the timeline, a release before its grasp or an overlap.
    """
    t = np.asarray(profiles.t, dtype=float)
    n = t.size
    old = [(s.grasp_index, s.release_index) for s in seg.subtasks]
    new = [(int(g), int(r)) for g, r in pairs]
    for g, r in new:
        if not 0 <= g <= r < n:
            raise SegmentationError(
                f"add_subtasks: expected 0 <= grasp <= release < {n}, found ({g}, {r})"
            )
        for g2, r2 in old:
            if g <= (n - 1 if r2 is None else r2) and g2 <= r:
                raise SegmentationError(
                    f"add_subtasks: ({g}, {r}) overlaps the subtask at frames ({g2}, {r2})"
                )
    if not new:
        return seg
    merged = sorted(old + new, key=lambda p: p[0])
    for (g1, r1), (g2, _) in zip(merged, merged[1:], strict=False):
        if r1 is None or r1 >= g2:
            raise SegmentationError(f"add_subtasks: subtasks at frames {g1} and {g2} overlap")
    dt = check_uniform_timeline(t)
    sig = _Signals(t, np.asarray(profiles.area, dtype=float), profiles.speed,
                   profiles.finger_motion, config, dt)  # fmt: skip
    # The segmentation's own warnings name its subtasks by number: renumber them.
    number = {k: merged.index(p) for k, p in enumerate(old)}

    def renumbered(w: str) -> str:
        m = re.match(r"subtask (\d+):", w)
        k = None if m is None else number.get(int(m.group(1)))
        return w if k is None else f"subtask {k}:{w[m.end() :]}"

    scene = {g for g, _ in new} | {s.grasp_index for s in seg.subtasks if s.found_by == "scene"}
    return Segmentation(
        subtasks=_subtasks(sig, merged, frozenset(scene)),
        episode_indices=seg.episode_indices,
        area_smoothed=seg.area_smoothed,
        warnings=tuple(renumbered(w) for w in seg.warnings) + tuple(warnings),
    )
