"""Pass 2, the grasp (analysis.md §4): re-orientation, contact web, virtual fingers, label.

The one implementation of the chain re-orient → contact web → virtual fingers → taxonomy, for
the pipeline, the benchmarks and the tuning tools alike (:func:`recognize_grasp`), and the
grasp of a subtask at its grasp frame (:func:`grasp_at_frame`): the still hand averaged there,
grasp "none" when it is not at the object.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.contacts import ContactWeb, contact_web
from grasptrace.correction import AfterEvidence, after_explained, estimate_correction
from grasptrace.errors import ConfigError
from grasptrace.fingers import FingersConfig, VirtualFingers, virtual_fingers
from grasptrace.friction import bears_weight
from grasptrace.hand import HandSegments
from grasptrace.proximity import segment_surface_distances
from grasptrace.reorientation import Reorientation
from grasptrace.search import SearchConfig, reorient
from grasptrace.surface import OrientedPoints
from grasptrace.taxonomy import LEAVES, GraspLabel, TaxonomyConfig, classify_grasp
from grasptrace.track import HandTrack
from grasptrace.transforms import invert_transform, make_transform

__all__ = [
    "GraspConfig",
    "GraspRecognition",
    "recognize_grasp",
    "grasp_at_frame",
    "hold_hands",
    "lifted_between",
    "after_evidence",
    "after_unexplained",
]


@dataclass(frozen=True)
class GraspConfig:
    """Pass 2 choices outside the search and the taxonomy.

    Attributes
    ----------
    contact_tolerance : float
        A segment touches the object when its surface is this close, m [paper: 1.0 cm].
    reorient : bool
        Run the re-orientation search (False measures what it buys).
    near_object_distance : float
        A grasp frame whose hand is farther than this from every object gives grasp "none", m.
    average_s : float
        Pass 2 uses the hand averaged over ± this around the grasp frame, s [ours: the hand is
        still there and glove noise is per sample; 0 uses the single frame].
    retry_unknown_radius : float
        When the contacts at the re-oriented pose fit no grasp rule (``unknown``) although
        the object moved with the hand (so it was held), the search is repeated with the cost
        radius widened to this, and its label is kept if it names a grasp, m; 0 disables
        [ours: analysis.md's 2 cm. The default 1 cm radius (see ``SearchConfig.cost_radius``)
        leaves out a digit that the tracker error put 1-2 cm off, which then stays off and
        leaves the grasp unnamed].
    lift_min : float
        With ``SearchConfig.reorient = "estimate"``: an object the hand moved and whose
        tracker sensor rose more than this during the hold was lifted, m; a lifted object
        was held against its weight by a grasp, so when the estimate's contacts name none
        (``unknown``), the least-energy correction whose contacts name one and can bear the
        weight (``hold_friction``) is taken [ours: a person sliding or turning an object on
        the table keeps the hand at its height to within a centimetre or so, one who carries
        it lifts it by several; the tracker's position error is millimetres]. 0 disables.
    hold_friction : float
        Friction coefficient of skin on the object for that test [ours: 1.0, the top of
        skin's 0.5-1 on common objects, so that only contacts no skin could hold with are
        refused; analysis.md §8's 0.5 is the robot's].
    unmoved_unknown_is_none : bool
        When the object did not move with the hand and the contacts fit no grasp rule
        (``unknown``), the grasp is reported as ``none``, with the reason in its decision
        path and a warning [ours: a grasp holds or moves its object; a hand whose object
        stayed put and whose contacts make no grasp reached for it, hovered over it or
        brushed it. The measured contacts of such a hand are the tracker's error: analysis.md
        §4's "no segment touches" holds for the true hand and fails for the measured one
        whenever the error brings it within the contact tolerance]. False keeps ``unknown``.
    hold_frames : int
        With ``SearchConfig.reorient = "estimate"``: finger configurations taken evenly inside
        the hold (between grasp and release, each averaged like the grasp frame) that the one
        correction must also fit; 0 uses the grasp frame alone [ours: the object is rigid in
        the hand and the tracker's error is held over the hold, so each is another
        measurement of the same contacts, with its own glove noise. Off: 2 frames changed a
        grasp or two of 132 on fresh suites at three times the CPU (BENCHMARKS.md)].
    """

    contact_tolerance: float = 0.01
    reorient: bool = True
    near_object_distance: float = 0.05
    average_s: float = 0.1
    retry_unknown_radius: float = 0.02
    lift_min: float = 0.02
    hold_friction: float = 1.0
    unmoved_unknown_is_none: bool = True
    hold_frames: int = 0

    def __post_init__(self) -> None:
        for name in ("retry_unknown_radius", "lift_min", "hold_friction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"GraspConfig.{name}: expected a finite value >= 0, found {v!r}")
        if int(self.hold_frames) != self.hold_frames or self.hold_frames < 0:
            raise ConfigError(
                f"GraspConfig.hold_frames: expected an integer >= 0, found {self.hold_frames!r}"
            )


@dataclass(frozen=True)
class GraspRecognition:
    """What Pass 2 found at one grasp.

    Attributes
    ----------
    label : GraspLabel or None
        None when the hand was not at the object (grasp "none" without contacts).
    web : ContactWeb or None
        The contacts at the corrected hand (None with ``label``).
    fingers : VirtualFingers or None
    reorientation : Reorientation or None
        The search's result (None when it was not run).
    T_W_correction : (4, 4) float
        The correction applied to the measured hand (identity without a search).
    pivot_W : (3,) float
        The point the search rotated about, m.
    segments_W : HandSegments or None
        The corrected hand (n == 1), in the world.
    warnings : tuple of str
        The search's and the retry's sentences (the label's, web's and fingers' own warnings
        stay with them).
    """

    label: GraspLabel | None
    web: ContactWeb | None
    fingers: VirtualFingers | None
    reorientation: Reorientation | None
    T_W_correction: np.ndarray
    pivot_W: np.ndarray
    segments_W: HandSegments | None
    warnings: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        """The taxonomy leaf ("none" when the hand was not at the object)."""
        return "none" if self.label is None else self.label.id

    @property
    def grasp_class(self) -> str | None:
        """``"power"``, ``"precision"`` or None."""
        return None if self.label is None else self.label.grasp_class


def _chain(segments, pivot_W, object_W, touched, config, search, fingers, taxonomy, hold, after):
    reo = None
    T_corr = np.eye(4)
    if config.reorient:
        reo = reorient(segments, pivot_W, object_W.points, search, touched, hold=hold, after=after)
        T_corr = reo.T_W_correction
    seg_c = segments.transformed(T_corr)
    web, vf, label = _label_at(seg_c, object_W, config, fingers, taxonomy)
    return reo, T_corr, seg_c, web, vf, label


def recognize_grasp(
    segments: HandSegments,
    pivot_W: np.ndarray,
    object_W: OrientedPoints,
    *,
    touched: bool = False,
    subject: str = "the grasp",
    object_name: str = "the object",
    config: GraspConfig | None = None,
    search: SearchConfig | None = None,
    fingers: FingersConfig | None = None,
    taxonomy: TaxonomyConfig | None = None,
    hold: HandSegments | None = None,
    after: AfterEvidence | None = None,
    lifted_up_W: np.ndarray | None = None,
) -> GraspRecognition:
    """Re-orient the measured hand, then its contact web, virtual fingers and grasp label.

    Parameters
    ----------
    segments : HandSegments
        The measured hand at the grasp (n == 1), in the world, m.
    pivot_W : (3,) float
        The tracker's sensor (the search rotates about it), m.
    object_W : OrientedPoints
        The object's oriented points posed in the world.
    touched : bool
        The object moved with the hand (see :func:`grasptrace.search.reorient`); then an
        ``unknown`` label is searched again with ``config.retry_unknown_radius``.
    subject, object_name : str
        How the warnings name the grasp ("subtask 2") and the object.
    config, search, fingers, taxonomy : optional
        The passes' parameters (their defaults when not given).
    hold : HandSegments, optional
        More frames of the hold for the estimate (:func:`hold_hands`).
    after : grasptrace.correction.AfterEvidence, optional
        The pose after the task for the estimate (:func:`after_evidence`).
    lifted_up_W : (3,) float, optional
        Given when the hand lifted the object (:func:`grasp_at_frame` decides): the table's
        unit normal. When the estimate's contacts name no grasp, its correction must then
        leave contacts that name one and can bear the object's weight (``config.lift_min``).

    Returns
    -------
    GraspRecognition
    """
    config, search = config or GraspConfig(), search or SearchConfig()
    fingers, taxonomy = fingers or FingersConfig(), taxonomy or TaxonomyConfig()
    pivot_W = np.asarray(pivot_W, dtype=float)
    reo, T_corr, seg_c, web, vf, label = _chain(
        segments, pivot_W, object_W, touched, config, search, fingers, taxonomy, hold, after
    )
    warnings = [] if reo is None else list(reo.warnings)
    if (lifted_up_W is not None and touched and reo is not None and search.reorient == "estimate"
            and label.id in ("unknown", "none")):  # fmt: skip
        # [ours] A lifted object was held against its weight by a grasp: among the
        # corrections, the one of least energy whose contacts name a grasp and can bear it.
        # Asked only when the contacts name none: the measured normals of a named grasp are
        # a few degrees off, and refusing it for them turned a right pinch into a hook
        # 19 degrees off (development suite 9300000+).
        held = _held_chain(segments, pivot_W, object_W, config, search, fingers, taxonomy,
                           hold, after, np.asarray(lifted_up_W, dtype=float))  # fmt: skip
        if held is not None:
            warnings.append(
                f"{subject}: {object_name!r} was lifted, but the contacts of the least-energy"
                f" correction name no grasp; the least-energy correction whose contacts name one"
                f" and can bear the object's weight ({held[0].angle_deg:.1f}° instead of"
                f" {reo.angle_deg:.1f}°) makes {held[-1].id!r}, which is kept"
            )
            reo, T_corr, seg_c, web, vf, label = held
    retry = config.retry_unknown_radius
    wide = _widened(search, retry)
    if label.id == "unknown" and touched and reo is not None and wide is not None:
        # [ours] The object moved with the hand, so it was held: a digit the tracker error put
        # beyond the cost radius may have been left off. Search again with the wider radius.
        again = _chain(
            segments, pivot_W, object_W, touched, config, wide, fingers, taxonomy, hold, after
        )
        if again[-1].id not in ("unknown", "none"):
            warnings.append(
                f"{subject}: the contacts fit no grasp rule though {object_name!r} moved with"
                f" the hand; with the search's cost radius at {retry * 100:.0f} cm they make"
                f" {again[-1].id!r}, which is kept"
            )
            warnings += list(again[0].warnings)
            reo, T_corr, seg_c, web, vf, label = again
    if label.id == "unknown" and not touched and config.unmoved_unknown_is_none:
        why = (f"{object_name!r} did not move with the hand and the contacts fit no grasp rule:"
               " no grasp (GraspConfig.unmoved_unknown_is_none)")  # fmt: skip
        name, grasp_class = LEAVES["none"]
        label = dataclasses.replace(label, id="none", name=name, grasp_class=grasp_class,
                                    path=label.path + (why,))  # fmt: skip
        warnings.append(f"{subject}: {why}")
    return GraspRecognition(label, web, vf, reo, T_corr, pivot_W, seg_c, tuple(warnings))


def _held_chain(segments, pivot_W, object_W, config, search, fingers, taxonomy, hold, after, up):
    """The estimate constrained to corrections whose contacts name a grasp and bear the
    object's weight along ``up``, then the chain there; None when it finds none."""
    verdicts: dict[bytes, bool] = {}

    def accept(W: np.ndarray, D: np.ndarray) -> np.ndarray:
        # Rotations that touch with the same segments share a verdict: the contact web is
        # built once per set (its normals hardly change over a few degrees).
        masks = D <= config.contact_tolerance
        out = np.zeros(len(W), dtype=bool)
        R = Rotation.from_rotvec(W).as_matrix()  # rotations about the pivot
        for i, T in enumerate(make_transform(R, pivot_W - R @ pivot_W)):
            key = masks[i].tobytes()
            if key not in verdicts:
                c = _label_at(segments.transformed(T), object_W, config, fingers, taxonomy)
                verdicts[key] = _holds(c[-1], c[0], up, config.hold_friction)
            out[i] = verdicts[key]
        return out

    reo = estimate_correction(
        segments, pivot_W, object_W.points, config=search.correction,
        weights=search.weight_array, touched=True, hold=hold, after=after, accept=accept,
        accept_reach=config.contact_tolerance + 0.005,  # exact past the tolerance
    )  # fmt: skip
    seg_c = segments.transformed(reo.T_W_correction)
    web, vf, label = _label_at(seg_c, object_W, config, fingers, taxonomy)
    if not _holds(label, web, up, config.hold_friction):
        return None
    return reo, reo.T_W_correction, seg_c, web, vf, label


def _label_at(seg_c, object_W, config, fingers, taxonomy):
    """Contact web, virtual fingers and label of a hand placed as given."""
    web = contact_web(seg_c, object_W, config.contact_tolerance)
    vf = virtual_fingers(web, fingers)
    return web, vf, classify_grasp(web, vf, seg_c, taxonomy)


def _holds(label, web, up_W, friction: float) -> bool:
    """Whether the contacts name a grasp and can bear the object's weight.

    Force balance only (a necessary condition): some non-negative combination of forces in
    the contacts' friction cones (pyramids of 8 sides, coefficient ``friction``) points up,
    along ``up_W``. A hand that pushes a lifted object from one side only, or presses it down
    from above, cannot hold it; two opposed contacts can, by friction; a hook under a handle
    can.
    """
    if label is None or label.id in ("unknown", "none") or web is None or not web.contacts:
        return False
    return bears_weight([c.normal for c in web.contacts], up_W, friction=friction)


def _widened(search: SearchConfig, radius: float) -> SearchConfig | None:
    """The re-orientation's parameters with its reach for contacts widened to ``radius`` (m):
    the search's cost radius, or the estimate's contact truncation; None when not wider."""
    if search.reorient == "estimate":
        if radius <= search.estimate_contact_radius:
            return None
        return dataclasses.replace(search, estimate_contact_radius=radius)
    if radius <= search.cost_radius:
        return None
    return dataclasses.replace(search, cost_radius=radius)


def _average_half_window(track: HandTrack, config: GraspConfig) -> int:
    """Frames on each side of a frame that ``config.average_s`` spans (the track's mean rate)."""
    span = max(float(track.t[-1] - track.t[0]), 1e-9)
    return int(round(config.average_s * track.n / span))


def hold_hands(track: HandTrack, k: int, end: int | None, config: GraspConfig):
    """The hold's finger configurations the tracker-error estimate also fits.

    Parameters
    ----------
    track : HandTrack
    k : int
        The grasp frame.
    end : int or None
        The release frame (None: none).
    config : GraspConfig
        ``hold_frames``, ``average_s``.

    Returns
    -------
    HandSegments or None
        ``config.hold_frames`` hands taken evenly inside (k, end), each averaged like the grasp
        frame and placed at the grasp frame's averaged hand pose: the object is rigid in the
        hand, so what differs between them is the fingers (and the glove's noise).
    """
    if end is None or config.hold_frames <= 0 or end <= k:
        return None
    half = _average_half_window(track, config)
    T_k, _ = track.averaged_pose_at(k, half)
    frames = []
    # interior frames only: at the release frame the fingers are already opening
    inner = np.linspace(k, end, config.hold_frames + 2)[1:-1]
    for j in np.unique(inner.round().astype(int)):
        if not track.frame_valid[j]:
            continue
        seg_j, _ = track.averaged_at(int(j), half)
        T_j, _ = track.averaged_pose_at(int(j), half)
        frames.append(seg_j.transformed(T_k @ invert_transform(T_j)))
    if not frames:
        return None
    return dataclasses.replace(
        frames[0],
        **{f: np.concatenate([getattr(x, f) for x in frames])
           for f in ("a", "b", "palm", "valid", "pad", "lateral")},
    )  # fmt: skip


def grasp_at_frame(
    track: HandTrack,
    k: int,
    object_W: OrientedPoints,
    *,
    end: int | None = None,
    touched: bool = False,
    subject: str = "the grasp",
    object_name: str = "the object",
    config: GraspConfig | None = None,
    search: SearchConfig | None = None,
    fingers: FingersConfig | None = None,
    taxonomy: TaxonomyConfig | None = None,
    after: AfterEvidence | None = None,
    up_W: np.ndarray | None = None,
) -> GraspRecognition:
    """Pass 2 at a subtask's grasp frame: the still hand averaged there, then the chain.

    Parameters
    ----------
    track : HandTrack
    k : int
        The grasp frame.
    object_W : OrientedPoints
        The object's oriented points posed in the world before the task.
    end : int, optional
        The release frame, for the estimate's hold frames (:func:`hold_hands`).
    touched, subject, object_name, config, search, fingers, taxonomy, after
        As for :func:`recognize_grasp`.
    up_W : (3,) float, optional
        The table's normal: with it, the object counts as lifted when the tracker sensor
        rose more than ``config.lift_min`` along it between ``k`` and ``end`` (see
        ``lifted_up_W`` of :func:`recognize_grasp`).

    Returns
    -------
    GraspRecognition
        With ``label`` None (grasp "none") when the hand is farther than
        ``config.near_object_distance`` from the object there.
    """
    config = config or GraspConfig()
    half = _average_half_window(track, config)
    seg_k, pivot = track.averaged_at(k, half)
    d = segment_surface_distances(seg_k, object_W.points)[0]
    nearest = float(np.min(d)) if np.isfinite(d).any() else float("inf")
    if nearest > config.near_object_distance:
        return GraspRecognition(
            None, None, None, None, np.eye(4), np.asarray(pivot, dtype=float), None,
            (f"{subject}: at the grasp frame ({track.t[k]:.2f} s) the hand is"
             f" {nearest * 100:.1f} cm from {object_name!r}: grasp 'none'",),
        )  # fmt: skip
    hold = None
    if config.reorient and search is not None and search.reorient == "estimate" and touched:
        hold = hold_hands(track, k, end, config)
    lifted = None
    if up_W is not None and touched and lifted_between(track, k, end, up_W, config=config):
        lifted = np.asarray(up_W, dtype=float) / np.linalg.norm(up_W)
    return recognize_grasp(
        seg_k, pivot, object_W, touched=touched, subject=subject, object_name=object_name,
        config=config, search=search, fingers=fingers, taxonomy=taxonomy, hold=hold,
        after=after, lifted_up_W=lifted,
    )  # fmt: skip


def lifted_between(
    track: HandTrack, k: int, end: int | None, up_W, *, config: GraspConfig | None = None
) -> bool:
    """Whether the tracker sensor rose more than ``config.lift_min`` along ``up_W`` between
    the grasp frame ``k`` and the release frame ``end`` (False without ``end`` or with
    ``lift_min`` 0): the hand lifted what it held (see ``GraspConfig.lift_min``)."""
    config = config or GraspConfig()
    if end is None or config.lift_min <= 0:
        return False
    up = np.asarray(up_W, dtype=float)
    up = up / np.linalg.norm(up)
    rise = (track.pivot_W[k : end + 1] - track.pivot_W[k]) @ up
    return bool(np.isfinite(rise).any() and float(np.nanmax(rise)) > config.lift_min)


def after_evidence(
    track: HandTrack,
    k: int,
    end: int,
    model: OrientedPoints,
    T_W_O_grasp: np.ndarray,
    T_W_O_after: np.ndarray,
    *,
    config: GraspConfig | None = None,
    first_look: Reorientation | None = None,
) -> AfterEvidence:
    """The pose after the task as evidence for the tracker-error estimate at grasp frame k.

    The measured motion is the sensor's (proximal) from the grasp frame, averaged as Pass 2
    averages it, to the release, averaged over the ``2 half + 1`` frames that end there (the
    hand is still holding the object then; after it the hand leaves). Averaging the tracker's
    position noise (0.5-2 mm per sample) matters: the signal is about 0.3 mm per degree of
    error. The fingers' (distal) motion is left out: from the glove's noise it adds more error
    than motion when the hand only carries the object (on the issue-16 tuning suite, pick and
    place, the RMS at the true correction was median 2.3 mm with Pass 3's distal motion, 0.9
    mm with the averaged sensor alone).

    Parameters
    ----------
    track : HandTrack
    k, end : int
        The grasp and the release frame.
    model : OrientedPoints
        The object's model (its own frame).
    T_W_O_grasp, T_W_O_after : (4, 4) float
        The object's pose when grasped and where 3DTM found it in the 'after' image.
    config : GraspConfig, optional
        ``average_s``.
    first_look : Reorientation, optional
        The correction found without this evidence (``AfterEvidence.start_W``).

    Returns
    -------
    grasptrace.correction.AfterEvidence
    """
    half = _average_half_window(track, config or GraspConfig())
    T_k, _ = track.averaged_pose_at(k, half)
    T_r, pivot_r = track.averaged_pose_at(max(k, end - half), half)
    return AfterEvidence(
        T_W_O_grasp=T_W_O_grasp,
        T_W_O_moved=T_r @ invert_transform(T_k) @ T_W_O_grasp,
        pivot_release_W=pivot_r,
        T_W_O_after=T_W_O_after,
        points_O=model.points,
        normals_O=model.normals,
        start_W=None
        if first_look is None
        else Rotation.from_matrix(first_look.T_W_correction[:3, :3]).as_rotvec(),
    )


def after_unexplained(
    track: HandTrack,
    k: int,
    after: AfterEvidence,
    *,
    config: GraspConfig | None = None,
    search: SearchConfig | None = None,
) -> str | None:
    """The warning the estimate gives when it drops the pose after the task as evidence at
    grasp frame ``k`` (no tracker error explains it: :func:`grasptrace.correction.
    after_explained`), or None when it would use it.

    Pass 2 given an evidence it drops is Pass 2 without it, the first look again: the
    pipeline asks this first and keeps the first look instead of repeating it.

    Parameters
    ----------
    track : HandTrack
    k : int
        The grasp frame.
    after : AfterEvidence
    config, search : optional
        ``average_s`` (the pivot is the sensor averaged as :func:`grasp_at_frame` averages
        it), and the estimate's ``max_deg`` and ``after_scale``.
    """
    config, search = config or GraspConfig(), search or SearchConfig()
    _, pivot = track.averaged_at(k, _average_half_window(track, config))
    return after_explained(after, pivot, config=search.correction)[1]
