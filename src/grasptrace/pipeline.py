"""The three passes in order: the only module that knows it (analysis.md).

Pass 1: motion profiles, breakpoints and phases; the moved objects' poses before the task
(elevation-map differencing, then 3DTM). Pass 2: at each grasp frame, re-orient the hand,
build the contact web, virtual fingers and the grasp label. Pass 3: propagate the correction,
move the object with the hand (proximal and distal motion), refine its pose after the task by
3DTM; with ``reorient = "estimate"``, Pass 2 and 3 again for each subtask whose object's
pose after the task 3DTM found, that pose now evidence on the tracker's error
(:class:`grasptrace.correction.AfterEvidence`); repetitive motion from the spectrogram of the
fingertip polygon area. The passes live in their modules; this one only calls them in order
and gathers their frozen results.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from dataclasses import dataclass

import numpy as np

from grasptrace.config import Config, load_config
from grasptrace.grasp import after_evidence, after_unexplained, grasp_at_frame
from grasptrace.hand import SEGMENT_INDEX
from grasptrace.io import Recording, load_recording
from grasptrace.localization import (
    locate_before,
    refine_after,
    table_scene,
    track_error,
    world_points,
)
from grasptrace.motion import object_motion, propagate_correction
from grasptrace.moves import scene_moves
from grasptrace.output import atomic_output_dir
from grasptrace.profiles import compute_profiles, savgol_window
from grasptrace.progress import Progress
from grasptrace.repetition import detect_repetition
from grasptrace.robot import robot_grasps
from grasptrace.segmentation import add_subtasks, segment
from grasptrace.task import Analysis, SubtaskResult
from grasptrace.track import HandTrack, hand_track
from grasptrace.transforms import invert_transform

__all__ = ["SubtaskResult", "Analysis", "analyze", "analyze_to_folder", "AnalyzeResult"]


def _moved(st, track: HandTrack, g, T_W_O_before: np.ndarray, window: int, order: int):
    """Pass 3 during manipulation: the object moved with the corrected hand, frames k..end."""
    k = st.grasp_frame_index
    end = st.release_index if st.release_index is not None else track.n - 1
    frames = np.arange(k, end + 1)
    T_W_Hs_c = propagate_correction(track.T_W_Hs[frames], 0, g.T_W_correction)
    seg_m = track.segments_at(frames).transformed(T_W_Hs_c @ invert_transform(track.T_W_Hs[frames]))
    ids = np.array([SEGMENT_INDEX[c.segment] for c in g.web.contacts], dtype=int)
    pts = np.array([c.hand_point for c in g.web.contacts]).reshape(-1, 3)
    motion = object_motion(
        seg_m, T_W_Hs_c, k=0, end=end - k, T_W_O_k=T_W_O_before, contact_segment_ids=ids,
        contact_points_W=pts, window=window, order=order,
    )  # fmt: skip
    return dataclasses.replace(motion, frames=motion.frames + k)


def _robot(st, track: HandTrack, g, loc, scene, config: Config) -> tuple:
    """The grasp for a robot (analysis.md §8), from the virtual fingers; () without a web."""
    if g is None or g.web is None:
        return ()
    # the approach: the corrected hand's palm normal (-z of H, hand-model.md)
    palm_normal = -(g.T_W_correction @ track.T_W_Hs[st.grasp_frame_index])[:3, 2]
    return tuple(
        robot_grasps(
            g.label,
            g.web,
            g.fingers,
            scene.models[loc.name],
            loc.T_W_O,
            scene.plane,
            config=config.robot,
            approach_W=palm_normal if np.isfinite(palm_normal).all() else None,
            pose_confirmed=loc.converged,
        )  # fmt: skip
    )


def _pass3(st, track: HandTrack, g, loc, recording: Recording, config: Config):
    """Pass 3 for one subtask: (motion, predicted pose after, track error, warnings)."""
    if g is None or g.web is None:
        return None, None, None, []
    p = config.profiles  # the paths of Pass 3 are measured as the profiles are smoothed
    window = savgol_window(recording.rate_hz, p.smoothing_s, p.smoothing_order,
                           p.no_smoothing_rate_hz)  # fmt: skip
    motion = _moved(st, track, g, loc.T_W_O, window, p.smoothing_order)
    w = list(motion.warnings)
    if st.release_index is None:
        w.append(f"subtask {st.index}: the object is still held at the end")
    obj = next((o for o in recording.objects if o.name == loc.name), None)
    return motion, motion.T_W_Os[-1], track_error(obj, track, motion), w


def _up(scene) -> np.ndarray | None:
    """The table's upward normal (None without a table plane)."""
    return None if scene.plane is None else scene.plane.normal


def _regrasp(st, r, track: HandTrack, scene, recording: Recording, config: Config, lap):
    """Pass 2 and 3 of a subtask again, the tracker-error estimate given the object's pose
    after the task (:func:`grasptrace.grasp.after_evidence`): (result, warnings, used), or
    None when there is no such pose or the object was not touched, held and put down. (Fingers
    that moved the object in the hand make the arm's motion a wrong prediction: the estimate
    then drops the evidence when no tracker error explains it, and Pass 2 would repeat the
    first look: the first look is kept, with the warning, and ``used`` is False; a symmetric
    object turned about its axis, a cap screwed, costs nothing.)"""
    g, loc = r.grasp, r.localization
    if (r.after is None or r.after.T_W_O is None or g is None or g.web is None
            or not loc.touched or st.release_index is None):  # fmt: skip
        return None
    model = scene.models[loc.name]
    evidence = after_evidence(
        track, st.grasp_frame_index, st.release_index, model, loc.T_W_O, r.after.T_W_O,
        config=config.grasp, first_look=g.reorientation,
    )  # fmt: skip
    why = after_unexplained(track, st.grasp_frame_index, evidence, config=config.grasp,
                            search=config.search)  # fmt: skip
    if why is not None:
        # the estimate would drop the evidence and repeat the first look: keep the first
        lap("grasp")
        kept = dataclasses.replace(g, warnings=g.warnings + (why,))
        return dataclasses.replace(r, grasp=kept), [why], False
    g = grasp_at_frame(
        track, st.grasp_frame_index, world_points(model, loc.T_W_O), end=st.release_index,
        touched=loc.touched, subject=f"subtask {st.index}", object_name=loc.name,
        config=config.grasp, search=config.search, fingers=config.fingers,
        taxonomy=config.taxonomy, after=evidence, up_W=_up(scene),
    )  # fmt: skip
    lap("grasp")
    robot = _robot(st, track, g, loc, scene, config)
    lap("robot")
    motion, T_pred, error, w = _pass3(st, track, g, loc, recording, config)
    lap("motion")
    result = dataclasses.replace(
        r, grasp=g, robot_grasps=robot, motion=motion, T_after_predicted=T_pred,
        track_error=error,
    )  # fmt: skip
    return result, list(g.warnings) + w, True


def analyze(recording: Recording, config: Config | None = None, progress=None) -> Analysis:
    """Run the three passes on a recording.

    Parameters
    ----------
    recording : Recording
    config : Config, optional
    progress : callable(str), optional
        Receives a line at each step.

    Returns
    -------
    Analysis
    """
    config = config or Config()
    say = progress or (lambda message: None)
    timings: dict[str, float] = {}
    warnings: list[str] = list(recording.warnings)
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - clock
        clock = now

    # ---- Pass 1: profiles and breakpoints
    say("pass 1: hand track and motion profiles")
    track = hand_track(recording)
    warnings += track.warnings
    origin = track.origin_W if track.global_motion else None
    profiles = compute_profiles(track.t, track.tips_W, origin, config.profiles)
    warnings += profiles.warnings
    seg = segment(profiles, config.segmentation)
    at = slice(len(warnings), len(warnings) + len(seg.warnings))  # replaced if renumbered
    warnings += seg.warnings
    lap("segmentation")
    say(f"pass 1: {seg.n} subtask(s) found")
    # The scene is read even without a grasp found: it may show an object the hand moved.
    scene = table_scene(recording, max(seg.n, int(config.moves.enabled)),
                        config=config.localization)  # fmt: skip
    warnings += scene.warnings
    lap("localization")
    moves, w = scene_moves(profiles, track.tips_W, seg, scene.regions, scene.plane,
                           config=config.moves)  # fmt: skip
    if moves:
        seg = add_subtasks(profiles, seg, moves, config=config.segmentation, warnings=w)
        warnings[at] = seg.warnings
        say(f"pass 1: {len(moves)} more subtask(s) from objects the range images show moved")
    lap("segmentation")

    results: list[SubtaskResult] = []
    used_regions: set[int] = set()
    last_pose: dict[str, np.ndarray] = {}
    for st in seg.subtasks:
        sw: list[str] = []
        loc, w = locate_before(
            st, track, recording, scene, used_regions=frozenset(used_regions),
            last_pose=last_pose, config=config.localization, registration=config.registration,
        )  # fmt: skip
        sw += w
        if loc is not None and loc.region_index is not None:
            used_regions.add(loc.region_index)
        lap("localization")
        # ---- Pass 2: the grasp
        g = None
        if loc is not None:
            g = grasp_at_frame(
                track, st.grasp_frame_index, world_points(scene.models[loc.name], loc.T_W_O),
                end=st.release_index, touched=loc.touched, subject=f"subtask {st.index}",
                object_name=loc.name, config=config.grasp, search=config.search,
                fingers=config.fingers, taxonomy=config.taxonomy, up_W=_up(scene),
            )  # fmt: skip
            sw += g.warnings
        lap("grasp")
        # ---- the grasp for a robot (analysis.md §8), from the virtual fingers
        robot = _robot(st, track, g, loc, scene, config)
        lap("robot")
        # ---- Pass 3: propagate the correction, move the object with the hand
        motion, T_pred, error, w = _pass3(st, track, g, loc, recording, config)
        sw += w
        if T_pred is not None:
            last_pose[loc.name] = T_pred
        lap("motion")
        results.append(
            SubtaskResult(
                index=st.index,
                grasp_time=st.grasp_time,
                release_time=st.release_time,
                phases={
                    "pregrasp": st.pregrasp,
                    "manipulation": st.manipulation,
                    "depart": st.depart,
                },  # fmt: skip
                grasp_frame=st.grasp_frame_index,
                localization=loc,
                grasp=g,
                motion=motion,
                T_after_predicted=T_pred,
                track_error=error,
                robot_grasps=robot,
                found_by=st.found_by,
            )
        )
        warnings += sw
        say(f"subtask {st.index}: {loc.name if loc else 'no object'}, grasp "
            f"{results[-1].grasp_id}")  # fmt: skip

    # ---- Pass 3: the 'after' image refines each object's pose after its last move
    if scene.after is not None:
        last_move = {
            r.object_name: i
            for i, r in enumerate(results)
            if r.T_after_predicted is not None and r.release_time is not None
        }
        for name, i in last_move.items():
            r = results[i]
            after, w = refine_after(
                r.index, scene.models[name], r.T_after_predicted, scene.after,
                config=config.localization, registration=config.registration,
            )  # fmt: skip
            results[i] = dataclasses.replace(r, after=after)
            warnings += w
        lap("motion")

    # ---- Pass 2 again where the pose after the task is known (reorient = "estimate")
    if config.search.reorient == "estimate" and config.search.estimate_after_weight > 0:
        for i, (st, r) in enumerate(zip(seg.subtasks, results, strict=True)):
            again = _regrasp(st, r, track, scene, recording, config, lap)
            if again is not None:
                results[i], w, used = again
                warnings += [x for x in w if x not in warnings]  # the first look's are in
                if used:
                    say(f"subtask {st.index}: grasp {results[i].grasp_id} with the pose after"
                        " the task")  # fmt: skip

    # ---- repetitive motion
    rep = None
    if seg.n == 0 and not track.global_motion:
        # [ours] wrist-local keypoints give no phases; the spectrogram of the fingertip polygon
        # area is still computed, over the whole recording, and reported as such.
        rep = detect_repetition(track.t, profiles.area, [(track.t[0], track.t[-1])],
                                config.repetition)  # fmt: skip
        warnings += list(rep.warnings)
        warnings.append(
            "no phases without hand motion: repetition was analysed over the whole recording"
        )
    if seg.n:
        intervals = [st.manipulation for st in seg.subtasks]
        rep = detect_repetition(track.t, profiles.area, intervals, config.repetition)
        warnings += list(rep.warnings)
        for i, r in enumerate(results):
            own = tuple(iv for iv in rep.intervals if iv.phase_index == i)
            results[i] = dataclasses.replace(r, repetitive=own)
    lap("repetition")
    return Analysis(recording, track, profiles, seg, tuple(results), rep, config, timings,
                    tuple(dict.fromkeys(warnings)))  # fmt: skip


@dataclass(frozen=True)
class AnalyzeResult:
    """What :func:`analyze_to_folder` wrote."""

    output: pathlib.Path
    analysis: Analysis
    summary: str


def analyze_to_folder(
    recording_path: str | pathlib.Path,
    output: str | pathlib.Path,
    *,
    force: bool = False,
    quiet: bool = False,
    config_path: str | pathlib.Path | None = None,
    config: Config | None = None,
) -> AnalyzeResult:
    """Load, analyze and write ``task.json``, ``profiles.csv`` and trajectories into a folder.

    The folder is built beside ``output`` and renamed into place when complete; an existing
    one is replaced only with ``force``. The recording is only read.
    """
    from grasptrace.report import write_report, write_report_inputs
    from grasptrace.task import human_summary, write_outputs

    progress = Progress(quiet)
    rec_path = pathlib.Path(recording_path)
    if config is None:
        config = load_config(config_path)
    # Fail on an existing output before doing any work.
    with atomic_output_dir(output, force=force, protect=(rec_path,)) as tmp:
        progress(f"reading {rec_path}")
        recording = load_recording(rec_path)
        analysis = analyze(recording, config, progress)
        progress("writing outputs")
        write_outputs(analysis, tmp)
        progress("writing the report")
        write_report_inputs(analysis, tmp)  # what a report from the folder alone needs
        write_report(tmp, analysis, quiet=quiet)
    out = pathlib.Path(output)
    return AnalyzeResult(out, analysis, human_summary(analysis, out))
