"""The three passes in order: the only module that knows it (analysis.md).

Pass 1: motion profiles, breakpoints and phases; the moved objects' poses before the task
(elevation-map differencing, then 3DTM). Pass 2: at each grasp frame, re-orient the hand,
build the contact web, virtual fingers and the grasp label. Pass 3: propagate the correction,
move the object with the hand (proximal and distal motion), refine its pose after the task by
3DTM; repetitive motion from the spectrogram of the fingertip polygon area.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from grasptrace.config import Config, load_config
from grasptrace.contacts import contact_web
from grasptrace.elevation import (
    ElevationMap,
    difference_regions,
    elevation_map,
    fit_table_plane,
    vanished_points,
)
from grasptrace.errors import GrasptraceError
from grasptrace.fingers import virtual_fingers
from grasptrace.hand import SEGMENT_INDEX, TIP_INDICES
from grasptrace.io import Recording, load_recording
from grasptrace.motion import ObjectMotion, object_motion, propagate_correction
from grasptrace.output import atomic_output_dir
from grasptrace.profiles import Profiles, compute_profiles
from grasptrace.proximity import segment_surface_distances
from grasptrace.registration import localize_best, register
from grasptrace.repetition import detect_repetition
from grasptrace.robot import robot_grasps
from grasptrace.search import reorient
from grasptrace.segmentation import Segmentation, segment
from grasptrace.surface import OrientedPoints, oriented_points_from_mesh
from grasptrace.taxonomy import classify_grasp, grasp_block
from grasptrace.track import HandTrack, hand_track
from grasptrace.transforms import apply_transform, invert_transform, rotate_vectors

__all__ = ["SubtaskResult", "Analysis", "analyze", "analyze_to_folder", "AnalyzeResult"]


class Progress:
    """Periodic progress lines on stderr (only on a terminal, and not when quiet)."""

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = not quiet and getattr(self.stream, "isatty", lambda: False)()
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if self.enabled:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=self.stream)


@dataclass(frozen=True)
class SubtaskResult:
    """What the passes found for one subtask (see task.json for the fields' meaning)."""

    index: int
    grasp_time: float
    release_time: float | None
    phases: dict
    grasp_frame: int
    object_name: str | None
    T_before: np.ndarray | None
    localization: dict | None
    grasp: dict
    motion: ObjectMotion | None
    T_after_predicted: np.ndarray | None
    T_after: np.ndarray | None
    after_localization: dict | None
    repetitive: tuple[dict, ...]
    track_error: dict | None = None
    robot_grasps: tuple = ()


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`analyze`."""

    recording: Recording
    track: HandTrack
    profiles: Profiles
    segmentation: Segmentation
    subtasks: tuple[SubtaskResult, ...]
    repetition: object | None
    config: Config
    timings: dict
    warnings: tuple[str, ...] = field(default=())


def _region_report(result) -> dict:
    return {
        "rms": None if result.rms is None else float(result.rms),
        "inlier_fraction": float(result.inlier_fraction),
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "sigma_final": float(result.sigma_final),
        "warnings": list(result.warnings),
    }


def _hand_point(track: HandTrack, k: int) -> np.ndarray:
    """A point standing for the hand at frame k: mean of the palm corners and fingertips."""
    pts = np.concatenate([track.segments_at(k).palm[0], track.keypoints_W[k, list(TIP_INDICES)]])
    return np.nanmean(pts, axis=0)


def _stack_under(points_W: np.ndarray, plane, tips_W: np.ndarray, radius: float):
    """What stands under the fingertips: ``(top, gross_W)`` or None.

    ``top``: the tallest, over the tips, of the 95th-percentile height (m above the table) of
    the range points within ``radius`` of a tip horizontally (tips with fewer than 10 such
    points say nothing); ``gross_W``: on the table under the mean of the points near any tip
    that reach within 1 cm of that top. None when nothing 1 cm high stands there.
    """
    h = plane.heights(points_W)
    d = points_W[:, None, :] - tips_W[None]  # (n, k, 3)
    d = d - (d @ plane.normal)[..., None] * plane.normal
    near = np.einsum("ijk,ijk->ij", d, d) <= radius**2  # (n, k)
    tops = [np.percentile(h[near[:, j]], 95) for j in range(near.shape[1])
            if near[:, j].sum() >= 10]  # fmt: skip
    if not tops or max(tops) <= 0.01:
        return None
    top = float(max(tops))
    high = points_W[near.any(axis=1) & (h >= top - 0.01)].mean(axis=0)
    return top, high - plane.normal * float(plane.heights(high[None])[0])


def _world_points(model: OrientedPoints, T_W_O: np.ndarray) -> OrientedPoints:
    return OrientedPoints(
        points=apply_transform(T_W_O, model.points),
        normals=rotate_vectors(T_W_O, model.normals),
        spacing=model.spacing,
    )


def _crop(points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    return points[np.linalg.norm(points - centre, axis=1) <= radius]


def _track_pose(obj, t: float) -> np.ndarray:
    """The object's tracked pose at time t (nearest sample)."""
    i = int(np.clip(np.searchsorted(obj.track_t, t), 0, obj.track_t.size - 1))
    return obj.track_T_W_O[i]


@dataclass
class _Scene:
    """Pass-1 scene facts shared by the subtasks."""

    models: dict
    before: object
    after: object
    plane: object = None
    regions: tuple | None = None
    after_map: ElevationMap | None = None
    before_map: ElevationMap | None = None
    used_regions: set = field(default_factory=set)
    last_pose: dict = field(default_factory=dict)


def _scene(recording: Recording, seg: Segmentation, config: Config, warnings: list) -> _Scene:
    """Oriented points of the models, the table plane and the before/after difference regions."""
    scene = _Scene(
        models={o.name: oriented_points_from_mesh(o.mesh) for o in recording.objects},
        before=recording.range_image("before"),
        after=recording.range_image("after"),
    )
    loc = config.localization
    if scene.before is None or not seg.n or not scene.models:
        return scene
    try:
        scene.plane = fit_table_plane(
            scene.before.points_W, rng=0, inlier_band=loc.table_inlier_band
        )
    except GrasptraceError as exc:
        warnings.append(f"{scene.before.file}: no table plane found ({exc}); objects not localized")
        return scene
    if scene.after is None:
        return scene
    try:
        m_before = elevation_map(scene.before.points_W, scene.plane, loc.cell)
        m_after = elevation_map(scene.after.points_W, scene.plane, loc.cell)
        scene.regions = difference_regions(
            m_before, m_after, loc.difference_threshold, loc.min_region_cells,
            loc.min_region_volume, loc.region_join_gap,
        )  # fmt: skip
        scene.after_map = m_after
        scene.before_map = m_before
    except GrasptraceError as exc:
        warnings.append(f"elevation maps could not be compared: {exc}")
        return scene
    if not any(r.kind == "taken" for r in scene.regions):
        warnings.append(
            "the before/after elevation maps show no place an object was taken from;"
            " objects are searched for near the hand at each grasp"
        )
    return scene


def _object_before(st, track: HandTrack, recording: Recording, scene: _Scene, config: Config,
                   sw: list):  # fmt: skip
    """Which object subtask ``st`` moves and its pose before: (name, T_W_O, report)."""
    hand_at_grasp = _hand_point(track, st.grasp_frame_index)
    tracked = [o for o in recording.objects if o.track_t is not None]
    if tracked:
        # A measured pose track gives the pose before the task directly (recording.md).
        d = [np.linalg.norm(_track_pose(o, st.grasp_time)[:3, 3] - hand_at_grasp)
             for o in tracked]  # fmt: skip
        obj = tracked[int(np.argmin(d))]
        return obj.name, _track_pose(obj, st.pregrasp[0]), {"method": "track", "converged": True,
                                                           "rms": None}  # fmt: skip
    if not scene.models:
        return None, None, None
    # An object moved earlier and grasped again: its pose after that move [analysis.md §3.5].
    prev = [(np.linalg.norm(T[:3, 3] - hand_at_grasp), n) for n, T in scene.last_pose.items()]
    prev = [p for p in prev if p[0] < config.localization.hand_search_radius]
    if prev:
        _, name = min(prev)
        return name, scene.last_pose[name], {"method": "previous subtask", "converged": True,
                                             "rms": None}  # fmt: skip
    if scene.plane is None or scene.before is None:
        sw.append(f"subtask {st.index}: no 'before' range image with a table: object not localized")
        return None, None, None
    gross = own = others = top = None
    if scene.regions:
        # [ours] each taken region goes to the subtask whose hand is nearest to it at the grasp
        cands = [
            (np.linalg.norm((r.centroid_W - hand_at_grasp)[:2]), i)
            for i, r in enumerate(scene.regions)
            if r.kind == "taken" and i not in scene.used_regions
        ]
        if cands:
            _, i = min(cands)
            scene.used_regions.add(i)
            gross = scene.regions[i].centroid_W
            top = scene.regions[i].top_height
            # [ours] Fit the points that are gone after the task: the moved object's own, so
            # that an object that stayed (the holder a key stood in) neither attracts the fit
            # nor wins the model choice by explaining itself.
            gone = vanished_points(
                scene.before.points_W,
                scene.after_map,
                config.localization.difference_threshold,
                scene.regions[i],
            )
            if gone.sum() >= config.registration.min_correspondences:
                own = scene.before.points_W[gone]
                # What stayed near the object may hide parts of it (a holder): occluders.
                reach = max(float(np.linalg.norm(m.points - m.points.mean(axis=0), axis=1).max())
                            for m in scene.models.values()) + 0.05  # fmt: skip
                pts = scene.before.points_W
                near = np.linalg.norm(pts - scene.regions[i].centroid_W, axis=1) <= 2 * reach
                others = pts[~gone & near]
    stacked = False
    tips = None
    if gross is None:
        # [ours] no difference region: the object is where the hand grasped it
        gross = hand_at_grasp - scene.plane.normal * float(
            scene.plane.heights(hand_at_grasp[None])[0]
        )
        sw.append(
            f"subtask {st.index}: no taken region for this grasp; the object was searched for"
            " below the hand"
        )
        # It may stand on another object (a cap turned on its jar): fit it up to the top of
        # what stands under the fingertips too, and prefer the model they are nearest to.
        tips = track.keypoints_W[st.grasp_frame_index, list(TIP_INDICES)]
        tips = tips[np.all(np.isfinite(tips), axis=1)]
        if tips.shape[0]:
            # The tallest thing under any fingertip (a thumb pressed on a key's side stands
            # by the key's top, the curled fingers over the table); the gross position under
            # it (a thin key held by its side lies 3-4 cm from the hand's centre).
            stack = _stack_under(scene.before.points_W, scene.plane, tips,
                                 config.localization.stack_radius)  # fmt: skip
            if stack is not None:
                stacked = True
                top, gross = stack
        else:
            tips = None
    cam = scene.before.camera_center_W
    if cam is None:
        cam = gross + np.array([0.0, 0.0, 1.0])
        sw.append(f"{scene.before.file}: no camera pose; visibility assumed from above")
    points = scene.before.points_W if own is None else own
    choice = localize_best(
        scene.models, points, gross, cam, scene.plane, config.registration, top_height=top,
        occluders_W=others, stacked=stacked, near_W=tips,
        free_space=scene.before_map,
    )  # fmt: skip
    if not choice.result.converged:
        sw.append(
            f"subtask {st.index}: 3DTM did not converge for {choice.name!r}; its pose before"
            " the task is uncertain"
        )
    report = {
        "method": "3DTM",
        "from_taken_region": own is not None,
        **_region_report(choice.result),
    }
    return choice.name, choice.result.T_W_O, report


def _grasp(st, track: HandTrack, model: OrientedPoints, name: str, T_before: np.ndarray,
           config: Config, sw: list, touched: bool = False, plane=None):  # fmt: skip
    """Pass 2 at the grasp frame: (grasp block, T_W_correction, contact web or None, robot
    grasps).

    ``touched``: the object was fitted to the points that vanished over a taken region (it
    moved), so the hand touched it (see :func:`grasptrace.search.reorient`). ``plane``: the
    table, which the robot grasps (analysis.md §8) must stay above."""
    k = st.grasp_frame_index
    grasp: dict = {"id": "none", "class": None, "name": "no grasp", "contacts": []}
    obj_W = _world_points(model, T_before)
    half = int(round(config.grasp.average_s * track.n / max(track.t[-1] - track.t[0], 1e-9)))
    seg_k, pivot = track.averaged_at(k, half)
    d = segment_surface_distances(seg_k, obj_W.points)[0]
    nearest = float(np.min(d)) if np.isfinite(d).any() else float("inf")
    if nearest > config.grasp.near_object_distance:
        sw.append(
            f"subtask {st.index}: at the grasp frame ({track.t[k]:.2f} s) the hand is"
            f" {nearest * 100:.1f} cm from {name!r}: grasp 'none'"
        )
        return grasp, np.eye(4), None, ()
    T_corr = np.eye(4)
    reo = None
    if config.grasp.reorient:
        reo = reorient(seg_k, pivot, obj_W.points, config.search, touched)
        T_corr = reo.T_W_correction
        sw += list(reo.warnings)
    seg_c = seg_k.transformed(T_corr)
    web = contact_web(seg_c, obj_W, config.grasp.contact_tolerance)
    vf = virtual_fingers(web, config.fingers)
    label = classify_grasp(web, vf, seg_c, config.taxonomy)
    retry = config.grasp.retry_unknown_radius
    if label.id == "unknown" and touched and reo is not None and retry > config.search.cost_radius:
        # [ours] The object moved with the hand, so it was held: a digit the tracker error put
        # beyond the cost radius may have been left off. Search again with the wider radius.
        reo2 = reorient(seg_k, pivot, obj_W.points,
                        dataclasses.replace(config.search, cost_radius=retry), touched)  # fmt: skip
        seg_2 = seg_k.transformed(reo2.T_W_correction)
        web_2 = contact_web(seg_2, obj_W, config.grasp.contact_tolerance)
        vf_2 = virtual_fingers(web_2, config.fingers)
        label_2 = classify_grasp(web_2, vf_2, seg_2, config.taxonomy)
        if label_2.id not in ("unknown", "none"):
            sw.append(
                f"subtask {st.index}: the contacts fit no grasp rule though {name!r} moved with"
                f" the hand; with the search's cost radius at {retry * 100:.0f} cm they make"
                f" {label_2.id!r}, which is kept"
            )
            sw += list(reo2.warnings)
            reo, seg_c, web, vf, label = reo2, seg_2, web_2, vf_2, label_2
            T_corr = reo2.T_W_correction
    grasp = grasp_block(web, vf, label)
    if reo is not None:
        grasp["reorientation"] = {
            "axis": [float(x) for x in reo.axis],
            "angle_deg": float(reo.angle_deg),
            "cost_before": float(reo.cost_before),
            "cost_after": float(reo.cost_after),
            "penetration_before": float(reo.penetration_before),
            "penetration_after": float(reo.penetration_after),
            "feasible": bool(reo.feasible),
            "n_feasible": int(reo.n_feasible),
            "penetration_bound": float(reo.penetration_bound),
            "pivot_W": [float(x) for x in pivot],
            "T_world_correction": [[float(v) for v in row] for row in T_corr],
        }
    # analysis.md §8: the robot grasps from the virtual fingers; the approach is the palm's
    # normal (-z of H, hand-model.md) of the corrected hand.
    palm_normal = -(T_corr @ track.T_W_Hs[k])[:3, 2]
    if not np.isfinite(palm_normal).all():
        palm_normal = None
    robot = robot_grasps(label, web, vf, model, T_before, plane, config=config.robot,
                         approach_W=palm_normal)  # fmt: skip
    return grasp, T_corr, web, robot


def _track_error(obj, track: HandTrack, motion: ObjectMotion) -> dict | None:
    """How far the derived object trajectory lies from a measured pose track."""
    if obj is None or obj.track_t is None:
        return None
    tt = track.t[motion.frames]
    ok = (tt >= obj.track_t[0]) & (tt <= obj.track_t[-1])
    if not ok.any():
        return None
    T_ref = np.array([_track_pose(obj, x) for x in tt[ok]])
    err = np.linalg.norm(motion.T_W_Os[ok, :3, 3] - T_ref[:, :3, 3], axis=1)
    return {
        "median_position_error_m": float(np.median(err)),
        "max_position_error_m": float(np.max(err)),
        "frames": int(ok.sum()),
    }


def _refine_after(index: int, model: OrientedPoints, T_pred: np.ndarray, after, config: Config,
                  sw: list):  # fmt: skip
    """3DTM on the 'after' image from the predicted pose alone [paper]: (T or None, report)."""
    r = float(np.linalg.norm(model.points, axis=1).max())
    scene = _crop(after.points_W, T_pred[:3, 3], r + 0.05)
    cam = after.camera_center_W
    if cam is None:
        cam = T_pred[:3, 3] + np.array([0.0, 0.0, 1.0])
    if len(scene) < 20:
        sw.append(
            f"subtask {index}: the 'after' range image has no points near the predicted pose"
            " (object outside the image?); pose not refined"
        )
        return None, None
    res = register(model, scene, T_pred, cam, config.registration)
    if not res.converged:
        sw.append(
            f"subtask {index}: 3DTM refinement after the task did not converge; the predicted"
            " pose is kept"
        )
        return None, _region_report(res)
    return res.T_W_O, _region_report(res)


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
    warnings += seg.warnings
    lap("segmentation")
    say(f"pass 1: {seg.n} subtask(s) found")
    scene = _scene(recording, seg, config, warnings)
    lap("localization")

    results: list[dict] = []
    for st in seg.subtasks:
        sw: list[str] = []
        k = st.grasp_frame_index
        name, T_before, loc_report = _object_before(st, track, recording, scene, config, sw)
        lap("localization")
        # ---- Pass 2: the grasp
        grasp, T_corr, web = {"id": "none", "class": None, "name": "no grasp"}, np.eye(4), None
        robot = ()
        if T_before is not None:
            touched = bool(loc_report and loc_report.get("from_taken_region"))
            grasp, T_corr, web, robot = _grasp(
                st, track, scene.models[name], name, T_before, config, sw, touched, scene.plane
            )
        lap("grasp")
        # ---- Pass 3: propagate the correction, move the object with the hand
        motion = T_pred = None
        if web is not None:
            # Only the manipulation frames k..end are needed: segments there, corrected.
            end = st.release_index if st.release_index is not None else track.n - 1
            frames = np.arange(k, end + 1)
            T_W_Hs_c = propagate_correction(track.T_W_Hs[frames], 0, T_corr)
            seg_m = track.segments_at(frames).transformed(
                T_W_Hs_c @ invert_transform(track.T_W_Hs[frames])
            )
            ids = np.array([SEGMENT_INDEX[c.segment] for c in web.contacts], dtype=int)
            pts = np.array([c.hand_point for c in web.contacts]).reshape(-1, 3)
            motion = object_motion(seg_m, T_W_Hs_c, 0, end - k, T_before, ids, pts)
            motion = dataclasses.replace(motion, frames=motion.frames + k)
            sw += list(motion.warnings)
            T_pred = motion.T_W_Os[-1]
            scene.last_pose[name] = T_pred
            if st.release_index is None:
                sw.append(f"subtask {st.index}: the object is still held at the end")
        lap("motion")
        obj = next((o for o in recording.objects if o.name == name), None)
        results.append(
            dict(
                index=st.index,
                grasp_time=st.grasp_time,
                release_time=st.release_time,
                phases={
                    "pregrasp": st.pregrasp,
                    "manipulation": st.manipulation,
                    "depart": st.depart,
                },  # fmt: skip
                grasp_frame=k,
                object_name=name,
                T_before=T_before,
                localization=loc_report,
                grasp=grasp,
                motion=motion,
                T_after_predicted=T_pred,
                T_after=None,
                after_localization=None,
                repetitive=(),
                track_error=None if motion is None else _track_error(obj, track, motion),
                robot_grasps=tuple(robot),
            )
        )
        warnings += sw
        say(f"subtask {st.index}: {name or 'no object'}, grasp {grasp['id']}")

    # ---- Pass 3: the 'after' image refines each object's pose after its last move
    if scene.after is not None:
        last_move = {
            r["object_name"]: i
            for i, r in enumerate(results)
            if r["T_after_predicted"] is not None and r["release_time"] is not None
        }
        for name, i in last_move.items():  # fmt: skip
            sw = []
            r = results[i]
            T, report = _refine_after(
                r["index"], scene.models[name], r["T_after_predicted"], scene.after, config, sw
            )
            r.update(T_after=T, after_localization=report)
            warnings += sw
        lap("motion")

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
        for r, reps in zip(results, _repetition_by_subtask(rep, intervals), strict=True):
            r["repetitive"] = reps
    lap("repetition")
    return Analysis(recording, track, profiles, seg, tuple(SubtaskResult(**r) for r in results),
                    rep, config, timings, tuple(dict.fromkeys(warnings)))  # fmt: skip


def _repetition_by_subtask(rep, intervals) -> list[tuple[dict, ...]]:
    out: list[list[dict]] = [[] for _ in intervals]
    for iv in rep.intervals:
        mid = 0.5 * (iv.start + iv.end)
        for i, (a, b) in enumerate(intervals):
            if a <= mid <= b:
                out[i].append(
                    {"start": float(iv.start), "end": float(iv.end),
                     "frequency_hz": float(iv.frequency_hz), "cycles": float(iv.cycles)}
                )  # fmt: skip
                break
    return [tuple(x) for x in out]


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
        from grasptrace.report import write_report

        write_report(tmp, analysis, quiet=quiet)
    out = pathlib.Path(output)
    return AnalyzeResult(out, analysis, human_summary(analysis, out))
