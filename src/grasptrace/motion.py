"""Pass 3: the object's motion during manipulation from the hand's motion (analysis.md §5).

The grasp transform ``G(t) = T_W_H(t) · D(t)`` combines the proximal motion (arm and wrist,
``T_W_H``) with the distal motion ``D(t)``: the rigid motion, in the hand frame H, of the
contact points of the touching segments from the grasp frame k to frame t (precision
handling). The object follows the total motion ``ΔT(k, t) = G(t) · G(k)⁻¹``:
``T_W_O(t) = ΔT(k, t) · T_W_O(k)`` [paper, eq. 1].

Which of the two dominates [paper: "which component of the hand/arm motion is contributing
to the object motion"]: the longer path of the object's centre, each path measured on the
motion smoothed like the motion profiles (analysis.md §1, Savitzky–Golay 0.2 s) [ours]. Why
smoothed: glove and tracker noise is broadband while people move their hands below a few
hertz, and a path length sums the noise of every frame: unsmoothed, 2° of glove noise made a
carried object's distal path as long as the arm's carrying it (the simulator's tuning suites,
BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasptrace.hand import SEGMENT_WEIGHTS, HandSegments
from grasptrace.profiles import smooth_rows
from grasptrace.transforms import apply_transform, invert_transform, make_transform

__all__ = [
    "ObjectMotion",
    "propagate_correction",
    "contact_anchors",
    "anchor_points",
    "weighted_rigid_fit",
    "object_motion",
    "smoothed_path",
]


@dataclass(frozen=True)
class ObjectMotion:
    """The object's trajectory over one manipulation phase.

    Attributes
    ----------
    frames : (m,) int
        Frame indices k … k+j of the manipulation phase.
    T_W_Os : (m, 4, 4) float
        Object poses in the world.
    D : (m, 4, 4) float
        Distal motions in H from frame k (identity at k).
    dominant : {"proximal", "distal"}
        Which motion moved the object's centre further (the module's docstring says how).
    proximal_path_m, distal_path_m : float
        Path lengths of the object's centre (its frame's origin) due to each motion, measured
        on the smoothed motion (:func:`smoothed_path`), m.
    warnings : tuple of str
    """

    frames: np.ndarray
    T_W_Os: np.ndarray
    D: np.ndarray
    dominant: str
    proximal_path_m: float
    distal_path_m: float
    warnings: tuple[str, ...] = ()


def propagate_correction(T_W_Hs: np.ndarray, k: int, T_W_correction: np.ndarray) -> np.ndarray:
    """Apply the Pass-2 correction found at frame k to every frame (analysis.md §5.1).

    The correction is a world-frame transform at frame k; expressed in the hand frame there,
    ``T_H_c = T_W_H(k)⁻¹ · C · T_W_H(k)``, it is applied to each frame: ``T_W_H(t) · T_H_c``.

    Parameters
    ----------
    T_W_Hs : (n, 4, 4) float
    k : int
    T_W_correction : (4, 4) float

    Returns
    -------
    (n, 4, 4) float
    """
    T_H_c = invert_transform(T_W_Hs[k]) @ T_W_correction @ T_W_Hs[k]
    return T_W_Hs @ T_H_c


def _bone_frames(segments: HandSegments) -> np.ndarray:
    """(n, 15, 3, 3) orthonormal frames (columns: bone, pad, lateral) of the capsules."""
    u = segments.b - segments.a
    with np.errstate(invalid="ignore", divide="ignore"):
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    return np.stack([u, segments.pad, segments.lateral], axis=-1)


def contact_anchors(
    segments_k: HandSegments, T_W_H_k: np.ndarray, segment_ids: np.ndarray, points_W: np.ndarray
) -> np.ndarray:
    """Coordinates of contact points in their segments' own frames at the grasp frame.

    Parameters
    ----------
    segments_k : HandSegments, n == 1
        The (corrected) hand at the grasp frame, world frame.
    T_W_H_k : (4, 4) float
    segment_ids : (c,) int
        Index into SEGMENT_NAMES of each contact's segment (0 = palm).
    points_W : (c, 3) float
        The contact points (on the hand's surface), world frame.

    Returns
    -------
    (c, 3) float
        For capsules: (along the bone from a, along pad, along lateral); for the palm: the
        point in H (the palm is rigid in H).
    """
    frames = _bone_frames(segments_k)[0]
    out = np.empty((len(segment_ids), 3))
    for j, (s, p) in enumerate(zip(segment_ids, points_W, strict=True)):  # c ≤ 16 contacts
        if s == 0:
            out[j] = apply_transform(invert_transform(T_W_H_k), p)
        else:
            out[j] = frames[s - 1].T @ (p - segments_k.a[0, s - 1])
    return out


def anchor_points(
    segments: HandSegments, T_W_Hs: np.ndarray, segment_ids: np.ndarray, anchors: np.ndarray
) -> np.ndarray:
    """The anchored contact points over frames, in the hand frame H.

    Returns
    -------
    (n, c, 3) float
    """
    frames = _bone_frames(segments)  # (n, 15, 3, 3)
    T_H_Ws = invert_transform(T_W_Hs)
    n = segments.n
    pts_H = np.empty((n, len(segment_ids), 3))
    for j, s in enumerate(segment_ids):  # loop over ≤ 16 contacts, vectorized over frames
        if s == 0:
            pts_H[:, j] = anchors[j]
        else:
            p_W = segments.a[:, s - 1] + np.einsum("nij,j->ni", frames[:, s - 1], anchors[j])
            pts_H[:, j] = apply_transform(T_H_Ws, p_W)
    return pts_H


def weighted_rigid_fit(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares rigid transforms mapping src to dst (Kabsch), batched.

    Parameters
    ----------
    src : (c, 3) float
    dst : (n, c, 3) float
    w : (c,) float, non-negative

    Returns
    -------
    (n, 4, 4) float
        With fewer than three contacts, or collinear ones, the rotation is not determined by
        the points and only the weighted centroid's translation is returned.
    """
    w = np.asarray(w, dtype=float) / np.sum(w)
    cs = w @ src
    cd = np.einsum("c,nci->ni", w, dst)
    A = src - cs
    B = dst - cd[:, None, :]
    H = np.einsum("c,ci,ncj->nij", w, A, B)
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", Vt, U)))
    Dm = np.zeros_like(H)
    Dm[:, 0, 0] = 1
    Dm[:, 1, 1] = 1
    Dm[:, 2, 2] = d
    R = np.einsum("nji,njk,nlk->nil", Vt, Dm, U)
    # Spread of the contacts: the second singular value of the source's own covariance.
    s_src = np.linalg.svd((A * np.sqrt(w)[:, None]), compute_uv=False)
    if len(src) < 3 or s_src.size < 2 or s_src[1] < 1e-3 * max(s_src[0], 1e-12):
        R = np.repeat(np.eye(3)[None], dst.shape[0], axis=0)
    t = cd - np.einsum("nij,j->ni", R, cs)
    return make_transform(R, t)


def smoothed_path(points: np.ndarray, *, window: int, order: int = 2) -> float:
    """Length of a point's path over frames, its frame-to-frame steps smoothed first.

    Parameters
    ----------
    points : (m, 3) float
        The point's positions, m.
    window, order : int
        Savitzky–Golay window (frames, odd; 0: no smoothing) and polynomial order
        (:func:`grasptrace.profiles.savgol_window`). A polynomial path of degree ≤ order
        keeps its length.

    Returns
    -------
    float
        m; 0 for fewer than two positions.
    """
    if len(points) < 2:
        return 0.0
    steps = smooth_rows(np.diff(np.asarray(points, dtype=float), axis=0), window, order)
    return float(np.linalg.norm(steps, axis=1).sum())


def object_motion(
    segments: HandSegments,
    T_W_Hs: np.ndarray,
    *,
    k: int,
    end: int,
    T_W_O_k: np.ndarray,
    contact_segment_ids: np.ndarray,
    contact_points_W: np.ndarray,
    window: int = 0,
    order: int = 2,
) -> ObjectMotion:
    """The object's trajectory from the grasp frame k to frame ``end`` (inclusive).

    Parameters
    ----------
    segments : HandSegments
        The (corrected) hand over all frames, world frame.
    T_W_Hs : (n, 4, 4) float
        The (corrected) hand frames.
    k, end : int
        Grasp and release frames.
    T_W_O_k : (4, 4) float
        The object's pose at the grasp frame.
    contact_segment_ids : (c,) int
        Segments of the contact web (SEGMENT_NAMES indices).
    contact_points_W : (c, 3) float
        Contact points on the hand's surface at frame k.
    window, order : int
        Smoothing of both motions before their paths are measured (:func:`smoothed_path`;
        the pipeline gives analysis.md §1's window, 0 leaves the paths unsmoothed).

    Returns
    -------
    ObjectMotion
    """
    warnings: list[str] = []
    frames = np.arange(k, end + 1)
    seg = HandSegments(
        segments.a[frames], segments.b[frames], segments.radius, segments.palm[frames],
        segments.palm_half_thickness, segments.valid[frames], segments.pad[frames],
        segments.lateral[frames],
    )  # fmt: skip
    T_hand = T_W_Hs[frames]
    ids = np.asarray(contact_segment_ids, dtype=int)
    if ids.size == 0:
        warnings.append("no contacts: the object is taken to move with the hand (no distal motion)")
        D = np.repeat(np.eye(4)[None], frames.size, axis=0)
    else:
        anchors = contact_anchors(seg.frame(0), T_hand[0], ids, np.asarray(contact_points_W))
        pts_H = anchor_points(seg, T_hand, ids, anchors)
        bad = ~np.all(np.isfinite(pts_H), axis=(1, 2))
        if bad.any():
            # frames with missing segments: hold the last good distal motion (reported)
            warnings.append(
                f"{int(bad.sum())} manipulation frames lack contact segments; their distal"
                " motion is held from the previous frame"
            )
            good = np.flatnonzero(~bad)
            fill = good[np.clip(np.searchsorted(good, np.arange(frames.size), "right") - 1, 0,
                                None)]  # fmt: skip
            pts_H = pts_H[fill]
        w = SEGMENT_WEIGHTS[ids]
        D = weighted_rigid_fit(pts_H[0], pts_H, w)
        D = D @ invert_transform(D[0])
    G = T_hand @ D
    delta = G @ invert_transform(G[0])
    T_W_Os = delta @ T_W_O_k
    # Which motion moved the object's centre further, on the smoothed motion.
    c_W = T_W_O_k[:3, 3]
    c_H = apply_transform(invert_transform(T_hand[0]), c_W)
    prox = apply_transform(T_hand, np.broadcast_to(c_H, (frames.size, 3)))
    dist = apply_transform(D, np.broadcast_to(c_H, (frames.size, 3)))
    prox_path = smoothed_path(prox, window=window, order=order)
    dist_path = smoothed_path(dist, window=window, order=order)
    dominant = "proximal" if prox_path >= dist_path else "distal"
    return ObjectMotion(frames, T_W_Os, D, dominant, prox_path, dist_path, tuple(warnings))
