"""Which object a subtask moves, and its pose before and after the task (analysis.md §3, §5).

Pass 1 finds the moved object in the 'before' range image: the table plane, the elevation
maps before and after and their difference regions (:func:`table_scene`), then for each
subtask the object at the hand (:func:`locate_before`): a measured pose track where the
recording has one, the pose after an earlier subtask's move, 3DTM on the points that
vanished over a taken region, or 3DTM on what stands under the fingertips. Pass 3 refines the
pose after the task by 3DTM on the 'after' image from the pose predicted by the hand's motion
(:func:`refine_after`). Every result is a frozen value; the pipeline only calls these in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasptrace.elevation import (
    ElevationMap,
    Region,
    TablePlane,
    difference_regions,
    elevation_map,
    fit_table_plane,
    height_under,
    vanished_points,
)
from grasptrace.errors import GrasptraceError
from grasptrace.hand import TIP_INDICES
from grasptrace.io import ObjectInfo, RangeImage, Recording
from grasptrace.motion import ObjectMotion
from grasptrace.registration import RegistrationConfig, RegistrationResult, localize_best, register
from grasptrace.surface import OrientedPoints, crop_near, oriented_points_from_mesh
from grasptrace.track import HandTrack
from grasptrace.transforms import apply_transform, rotate_vectors

__all__ = [
    "LocalizationConfig",
    "TableScene",
    "ObjectLocalization",
    "AfterLocalization",
    "TrackComparison",
    "table_scene",
    "scene_of_images",
    "locate_before",
    "refine_after",
    "track_error",
    "world_points",
    "stack_under",
]


@dataclass(frozen=True)
class LocalizationConfig:
    """Elevation maps, gross position and the crops around objects (analysis.md §3.1–3.2, §5).

    Attributes
    ----------
    table_inlier_band : float
        RANSAC inlier band of the table plane, m.
    cell : float
        Elevation-map cell, m.
    difference_threshold : float
        Height difference that marks a cell as taken or put, m.
    min_region_cells : int
        Smallest connected region kept.
    min_region_volume : float
        A smaller region is kept too when the volume it gained or lost is at least this, m³
        [ours: 2 cm³; a key standing in a holder covers a single row of cells].
    region_join_gap : float
        Changed cells this close are one region, m [ours: 1 cm; a key's top edge seen
        edge-on breaks into pieces a few cells apart].
    stack_radius : float
        Without a taken region, the height of what stands under the grasping fingertips is
        read within this horizontal distance of each, m [ours]; the object is then fitted up
        to the tallest as well (it may stand on another object).
    stack_min_points : int
        A fingertip with fewer range points than this within ``stack_radius`` says nothing
        about what stands under it [ours: a few stray points are noise, not a surface].
    stack_percentile : float
        The height under a fingertip is this percentile of its points' heights [ours: the
        top of what is there, robust to a few outliers of the range sensor].
    stack_min_height : float
        Something lower than this above the table is the table itself, m [ours: 1 cm, twice
        the difference threshold and above the table's noise].
    stack_top_band : float
        The gross position is under the points within this of the top, m [ours: 1 cm].
    hand_search_radius : float
        Without a usable difference, the object is searched for within this distance of the
        hand at the grasp frame; an earlier subtask's object counts as grasped again when its
        pose is within this of the hand, m [ours].
    occluder_margin : float
        What stayed within twice (the largest model's radius + this) of a taken region may
        hide the moved object (a holder): it is passed to 3DTM as an occluder, m [ours].
    after_crop_margin : float
        The 'after' image is cropped to the model's radius + this around the predicted pose
        for the refinement, m [ours: the prediction is within a few cm, analysis.md §5].
    after_min_points : int
        Fewer 'after' points than this near the predicted pose: the object left the image,
        its pose is not refined [ours].
    camera_fallback_height : float
        A range image without a camera pose is taken as seen from this far straight above the
        object (visibility for 3DTM), m [ours: a table-top camera about 1 m up].
    """

    table_inlier_band: float = 0.003
    cell: float = 0.003
    difference_threshold: float = 0.005
    min_region_cells: int = 20
    min_region_volume: float = 2e-6
    region_join_gap: float = 0.01
    stack_radius: float = 0.02
    stack_min_points: int = 10
    stack_percentile: float = 95.0
    stack_min_height: float = 0.01
    stack_top_band: float = 0.01
    hand_search_radius: float = 0.15
    occluder_margin: float = 0.05
    after_crop_margin: float = 0.05
    after_min_points: int = 20
    camera_fallback_height: float = 1.0


@dataclass(frozen=True)
class TableScene:
    """Pass-1 facts about the table shared by every subtask.

    Attributes
    ----------
    models : dict of str to OrientedPoints
        Each object's oriented points, in its own frame.
    before, after : RangeImage or None
        The range images.
    plane : TablePlane or None
        The table, fitted to the 'before' image (None without one, or when no plane fits).
    regions : tuple of Region or None
        The before/after difference regions (None without both images and a plane).
    before_map, after_map : ElevationMap or None
    warnings : tuple of str
    """

    models: dict[str, OrientedPoints]
    before: RangeImage | None
    after: RangeImage | None
    plane: TablePlane | None = None
    regions: tuple[Region, ...] | None = None
    before_map: ElevationMap | None = None
    after_map: ElevationMap | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ObjectLocalization:
    """The object a subtask moves and its pose before the task.

    Attributes
    ----------
    name : str
        The object's name in the recording.
    T_W_O : (4, 4) float
        Its pose in the world before the task.
    method : {"track", "previous subtask", "3DTM"}
        A measured pose track, the pose after an earlier subtask's move, or a 3DTM fit.
    converged : bool
    rms : float or None
        3DTM's residual, m (None for the other methods).
    from_taken_region : bool or None
        3DTM only: fitted to the points that vanished over a taken region (so the object
        moved: the hand touched it).
    registration : RegistrationResult or None
        3DTM's fit.
    region_index : int or None
        The difference region this subtask took (it is not given to a later subtask).
    """

    name: str
    T_W_O: np.ndarray
    method: str
    converged: bool
    rms: float | None = None
    from_taken_region: bool | None = None
    registration: RegistrationResult | None = None
    region_index: int | None = None

    @property
    def touched(self) -> bool:
        """The object moved with the hand (fitted over a taken region)."""
        return bool(self.from_taken_region)


@dataclass(frozen=True)
class AfterLocalization:
    """3DTM on the 'after' image from the predicted pose [paper].

    Attributes
    ----------
    T_W_O : (4, 4) float or None
        The refined pose; None when the fit did not converge (the prediction stands).
    registration : RegistrationResult
        The fit.
    """

    T_W_O: np.ndarray | None
    registration: RegistrationResult


@dataclass(frozen=True)
class TrackComparison:
    """How far the object trajectory derived from the hand lies from a measured pose track.

    Attributes
    ----------
    median_position_error_m, max_position_error_m : float
    frames : int
        Frames compared (those within the track's time span).
    """

    median_position_error_m: float
    max_position_error_m: float
    frames: int


def world_points(model: OrientedPoints, T_W_O: np.ndarray) -> OrientedPoints:
    """The model's oriented points posed in the world."""
    return OrientedPoints(
        points=apply_transform(T_W_O, model.points),
        normals=rotate_vectors(T_W_O, model.normals),
        spacing=model.spacing,
    )


def stack_under(
    points_W: np.ndarray, plane: TablePlane, tips_W: np.ndarray, *, config: LocalizationConfig
) -> tuple[float, np.ndarray] | None:
    """What stands under the fingertips: ``(top, gross_W)`` or None.

    Parameters
    ----------
    points_W : (n, 3) float
        Range points, m.
    plane : TablePlane
    tips_W : (k, 3) float
        Fingertips, m.
    config : LocalizationConfig
        ``stack_radius``, ``stack_min_points``, ``stack_percentile``, ``stack_min_height``
        and ``stack_top_band``.

    Returns
    -------
    (float, (3,) float) or None
        ``top``: the tallest, over the tips, of the ``stack_percentile`` height (m above the
        table) of the points within ``stack_radius`` of a tip horizontally; ``gross_W``: on
        the table under the mean of the points near any tip that reach within
        ``stack_top_band`` of that top. None when nothing ``stack_min_height`` high stands
        there.
    """
    h = plane.heights(points_W)
    d = points_W[:, None, :] - tips_W[None]  # (n, k, 3)
    d = d - (d @ plane.normal)[..., None] * plane.normal
    near = np.einsum("ijk,ijk->ij", d, d) <= config.stack_radius**2  # (n, k)
    tops = [np.percentile(h[near[:, j]], config.stack_percentile) for j in range(near.shape[1])
            if near[:, j].sum() >= config.stack_min_points]  # fmt: skip
    if not tops or max(tops) <= config.stack_min_height:
        return None
    top = float(max(tops))
    high = points_W[near.any(axis=1) & (h >= top - config.stack_top_band)].mean(axis=0)
    return top, high - plane.normal * float(plane.heights(high[None])[0])


def table_scene(recording: Recording, n_subtasks: int, *, config: LocalizationConfig) -> TableScene:
    """The models' oriented points, the table plane and the before/after difference regions.

    Parameters
    ----------
    recording : Recording
    n_subtasks : int
        Subtasks found; with none, nothing is localized (only the models are prepared).
    config : LocalizationConfig

    Returns
    -------
    TableScene
        Its ``warnings`` say what could not be had (no table plane, maps that cannot be
        compared, no taken region).
    """
    models = {o.name: oriented_points_from_mesh(o.mesh) for o in recording.objects}
    before, after = recording.range_image("before"), recording.range_image("after")
    if before is None or not n_subtasks or not models:
        return TableScene(models=models, before=before, after=after)
    return scene_of_images(models, before, after, config=config)


def scene_of_images(
    models: dict[str, OrientedPoints],
    before: RangeImage,
    after: RangeImage | None,
    *,
    config: LocalizationConfig,
) -> TableScene:
    """:func:`table_scene` from the models and the range images themselves."""
    try:
        plane = fit_table_plane(before.points_W, rng=0, inlier_band=config.table_inlier_band)
    except GrasptraceError as exc:
        return TableScene(
            models, before, after,
            warnings=(f"{before.file}: no table plane found ({exc}); objects not localized",),
        )  # fmt: skip
    if after is None:
        return TableScene(models, before, after, plane)
    try:
        m_before = elevation_map(before.points_W, plane, config.cell)
        m_after = elevation_map(after.points_W, plane, config.cell)
        regions = difference_regions(
            m_before, m_after, threshold=config.difference_threshold,
            min_cells=config.min_region_cells, min_volume=config.min_region_volume,
            join_gap=config.region_join_gap,
        )  # fmt: skip
    except GrasptraceError as exc:
        return TableScene(
            models, before, after, plane,
            warnings=(f"elevation maps could not be compared: {exc}",),
        )  # fmt: skip
    warnings = ()
    if not any(r.kind == "taken" for r in regions):
        warnings = (
            "the before/after elevation maps show no place an object was taken from;"
            " objects are searched for near the hand at each grasp",
        )
    return TableScene(models, before, after, plane, tuple(regions), m_before, m_after, warnings)


def _hand_point(track: HandTrack, k: int) -> np.ndarray:
    """A point standing for the hand at frame k: mean of the palm corners and fingertips."""
    pts = np.concatenate([track.segments_at(k).palm[0], track.keypoints_W[k, list(TIP_INDICES)]])
    return np.nanmean(pts, axis=0)


def _fingertips(track: HandTrack, k: int) -> np.ndarray | None:
    """(j, 3) float: the fingertips seen at frame k, or None."""
    tips = track.keypoints_W[k, list(TIP_INDICES)]
    tips = tips[np.all(np.isfinite(tips), axis=1)]
    return tips if tips.shape[0] else None


def _track_pose(obj: ObjectInfo, t: float) -> np.ndarray:
    """The object's tracked pose at time t (nearest sample)."""
    i = int(np.clip(np.searchsorted(obj.track_t, t), 0, obj.track_t.size - 1))
    return obj.track_T_W_O[i]


def _model_reach(models: dict[str, OrientedPoints]) -> float:
    """The largest model's radius about its centroid, m."""
    return max(
        float(np.linalg.norm(m.points - m.points.mean(axis=0), axis=1).max())
        for m in models.values()
    )


def locate_before(
    st,
    track: HandTrack,
    recording: Recording,
    scene: TableScene,
    *,
    used_regions: frozenset[int] = frozenset(),
    last_pose: dict[str, np.ndarray] | None = None,
    config: LocalizationConfig,
    registration: RegistrationConfig,
) -> tuple[ObjectLocalization | None, tuple[str, ...]]:
    """Which object subtask ``st`` moves and its pose before the task.

    Parameters
    ----------
    st : grasptrace.segmentation.Subtask
    track : HandTrack
    recording : Recording
    scene : TableScene
    used_regions : frozenset of int
        Difference regions earlier subtasks took.
    last_pose : dict of str to (4, 4) float, optional
        Each object's pose after an earlier subtask moved it.
    config : LocalizationConfig
    registration : RegistrationConfig

    Returns
    -------
    (ObjectLocalization or None, tuple of str)
        None when no object could be localized; the warnings of this subtask.
    """
    sw: list[str] = []
    hand_at_grasp = _hand_point(track, st.grasp_frame_index)
    tracked = [o for o in recording.objects if o.track_t is not None]
    if tracked:
        # A measured pose track gives the pose before the task directly (recording.md).
        d = [np.linalg.norm(_track_pose(o, st.grasp_time)[:3, 3] - hand_at_grasp)
             for o in tracked]  # fmt: skip
        obj = tracked[int(np.argmin(d))]
        T = _track_pose(obj, st.pregrasp[0])
        return ObjectLocalization(obj.name, T, "track", True), ()
    if not scene.models:
        return None, ()
    # An object moved earlier and grasped again: its pose after that move [analysis.md §3.5].
    prev = [(np.linalg.norm(T[:3, 3] - hand_at_grasp), n) for n, T in (last_pose or {}).items()]
    prev = [p for p in prev if p[0] < config.hand_search_radius]
    if prev:
        _, name = min(prev)
        return ObjectLocalization(name, last_pose[name], "previous subtask", True), ()
    if scene.plane is None or scene.before is None:
        sw.append(f"subtask {st.index}: no 'before' range image with a table: object not localized")
        return None, tuple(sw)
    gross = own = others = top = region_index = None
    if scene.regions:
        # [ours] each taken region goes to the subtask whose hand is nearest to it at the grasp
        cands = [
            (np.linalg.norm((r.centroid_W - hand_at_grasp)[:2]), i)
            for i, r in enumerate(scene.regions)
            if r.kind == "taken" and i not in used_regions
        ]
        if cands:
            _, region_index = min(cands)
            region = scene.regions[region_index]
            gross, top = region.centroid_W, region.top_height
            # [ours] Fit the points that are gone after the task: the moved object's own, so
            # that an object that stayed (the holder a key stood in) neither attracts the fit
            # nor wins the model choice by explaining itself.
            gone = vanished_points(
                scene.before.points_W, scene.after_map, config.difference_threshold, region
            )
            if gone.sum() >= registration.min_correspondences:
                own = scene.before.points_W[gone]
                # What stayed near the object may hide parts of it (a holder): occluders.
                reach = _model_reach(scene.models) + config.occluder_margin
                pts = scene.before.points_W
                near = np.linalg.norm(pts - region.centroid_W, axis=1) <= 2 * reach
                others = pts[~gone & near]
    stacked = False
    tips = _fingertips(track, st.grasp_frame_index)
    if own is not None:
        # [ours] An object lifted off another (a cap unscrewed from its jar, a block off a
        # stack) leaves its support behind: the 'after' image stands high under the points
        # that vanished. Then it stood on the support, up to the region's top, and the model
        # the grasping fingertips are nearest to is the one that moved (the jar explains more
        # of the points but stayed).
        floor = height_under(own, scene.after_map)
        stacked = floor is not None and floor > config.stack_min_height and tips is not None
    near_tips = tips if stacked else None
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
        near_tips = tips
        if tips is not None:
            # The tallest thing under any fingertip (a thumb pressed on a key's side stands
            # by the key's top, the curled fingers over the table); the gross position under
            # it (a thin key held by its side lies 3-4 cm from the hand's centre).
            stack = stack_under(scene.before.points_W, scene.plane, tips, config=config)
            if stack is not None:
                stacked = True
                top, gross = stack
    cam = scene.before.camera_center_W
    if cam is None:
        cam = gross + np.array([0.0, 0.0, config.camera_fallback_height])
        sw.append(f"{scene.before.file}: no camera pose; visibility assumed from above")
    points = scene.before.points_W if own is None else own
    choice = localize_best(
        scene.models, points, gross, cam, table_plane=scene.plane, config=registration,
        top_height=top, occluders_W=others, stacked=stacked, near_W=near_tips,
        free_space=scene.before_map,
    )  # fmt: skip
    if not choice.result.converged:
        sw.append(
            f"subtask {st.index}: 3DTM did not converge for {choice.name!r}; its pose before"
            " the task is uncertain"
        )
    res = choice.result
    loc = ObjectLocalization(
        name=choice.name,
        T_W_O=res.T_W_O,
        method="3DTM",
        converged=bool(res.converged),
        rms=None if res.rms is None else float(res.rms),
        from_taken_region=own is not None,
        registration=res,
        region_index=region_index,
    )
    return loc, tuple(sw)


def refine_after(
    index: int,
    model: OrientedPoints,
    T_W_O_predicted: np.ndarray,
    after: RangeImage,
    *,
    config: LocalizationConfig,
    registration: RegistrationConfig,
) -> tuple[AfterLocalization | None, tuple[str, ...]]:
    """3DTM on the 'after' image from the predicted pose alone [paper].

    Parameters
    ----------
    index : int
        The subtask (for the warnings).
    model : OrientedPoints
    T_W_O_predicted : (4, 4) float
        The pose after the task predicted by the hand's motion.
    after : RangeImage
    config : LocalizationConfig
        ``after_crop_margin``, ``after_min_points``, ``camera_fallback_height``.
    registration : RegistrationConfig

    Returns
    -------
    (AfterLocalization or None, tuple of str)
        None when the image has too few points near the prediction.
    """
    r = float(np.linalg.norm(model.points, axis=1).max())
    points = crop_near(after.points_W, T_W_O_predicted[None, :3, 3], r + config.after_crop_margin)
    cam = after.camera_center_W
    if cam is None:
        cam = T_W_O_predicted[:3, 3] + np.array([0.0, 0.0, config.camera_fallback_height])
    if len(points) < config.after_min_points:
        return None, (
            f"subtask {index}: the 'after' range image has no points near the predicted pose"
            " (object outside the image?); pose not refined",
        )
    res = register(model, points, T_W_O_predicted, cam, registration)
    if not res.converged:
        return AfterLocalization(None, res), (
            f"subtask {index}: 3DTM refinement after the task did not converge; the predicted"
            " pose is kept",
        )
    return AfterLocalization(res.T_W_O, res), ()


def track_error(
    obj: ObjectInfo | None, track: HandTrack, motion: ObjectMotion
) -> TrackComparison | None:
    """How far the derived object trajectory lies from a measured pose track.

    Returns
    -------
    TrackComparison or None
        None without a track, or when no frame of the motion falls within it.
    """
    if obj is None or obj.track_t is None:
        return None
    tt = track.t[motion.frames]
    ok = (tt >= obj.track_t[0]) & (tt <= obj.track_t[-1])
    if not ok.any():
        return None
    i = np.clip(np.searchsorted(obj.track_t, tt[ok]), 0, obj.track_t.size - 1)
    err = np.linalg.norm(motion.T_W_Os[ok, :3, 3] - obj.track_T_W_O[i, :3, 3], axis=1)
    return TrackComparison(float(np.median(err)), float(np.max(err)), int(ok.sum()))
