"""The hand over time in the world: keypoints, hand frames and segments for every frame.

Built from a :class:`~grasptrace.io.Recording` by the glove path (forward kinematics placed by
the tracker) or the keypoint path (hand frames from the keypoints themselves).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasptrace.hand import (
    TIP_INDICES,
    HandModel,
    HandSegments,
    hand_frames_from_keypoints,
    segments_from_glove,
    segments_from_keypoints,
)
from grasptrace.io import Recording

__all__ = ["HandTrack", "hand_track"]


@dataclass(frozen=True)
class HandTrack:
    """The hand in the world over the uniform timeline.

    Attributes
    ----------
    t : (n,) float, s
    source : {"glove", "keypoints"}
    model : HandModel
    T_W_Hs : (n, 4, 4) float
        Hand frames (identity where ``frame_valid`` is False).
    keypoints_W : (n, 21, 3) float
        NaN where missing.
    keypoint_valid : (n, 21) bool
    segments : HandSegments
        In the world frame.
    pivot_W : (n, 3) float
        The point the Pass-2 search rotates about: the tracker sensor (glove path) or the wrist.
    frame_valid : (n,) bool
        False in gaps or where the hand frame cannot be formed.
    global_motion : bool
        False for wrist-local keypoints (no motion of the hand in the world is known).
    warnings : tuple of str
    """

    t: np.ndarray
    source: str
    model: HandModel
    T_W_Hs: np.ndarray
    keypoints_W: np.ndarray
    keypoint_valid: np.ndarray
    segments: HandSegments
    pivot_W: np.ndarray
    frame_valid: np.ndarray
    global_motion: bool
    warnings: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return self.t.shape[0]

    @property
    def tips_W(self) -> np.ndarray:
        """(n, 5, 3) float: fingertips thumb, index, middle, ring, little (NaN where missing)."""
        return self.keypoints_W[:, list(TIP_INDICES)]

    @property
    def origin_W(self) -> np.ndarray:
        """(n, 3) float: origin of H (the wrist), NaN where the frame is invalid."""
        o = self.T_W_Hs[:, :3, 3].copy()
        o[~self.frame_valid] = np.nan
        return o


def hand_track(recording: Recording, *, prefer: str = "glove") -> HandTrack:
    """Hand keypoints, frames and segments in the world for every frame of a recording.

    Parameters
    ----------
    recording : Recording
    prefer : {"glove", "keypoints"}
        Which source to use when a recording has both.

    Returns
    -------
    HandTrack
    """
    model: HandModel = recording.model
    warnings: list[str] = []
    use_glove = recording.glove_rad is not None and (
        prefer == "glove" or recording.keypoints_W is None
    )
    if use_glove:
        glove = np.nan_to_num(recording.glove_rad)  # gap frames are masked by frame_valid
        T_W_Hs = recording.T_W_Hs
        kp, seg = segments_from_glove(glove, T_W_Hs, model)
        valid = recording.frame_valid.copy()
        kp[~valid] = np.nan
        kv = np.repeat(valid[:, None], 21, axis=1)
        seg = _mask_segments(seg, valid)
        pivot = recording.T_W_Rs[:, :3, 3].copy()
        return HandTrack(recording.t, "glove", model, T_W_Hs, kp, kv, seg, pivot, valid, True,
                         tuple(warnings))  # fmt: skip
    kp = recording.keypoints_W
    T_W_Hs, ok = hand_frames_from_keypoints(kp, model.side)
    valid = recording.frame_valid & ok
    kv = np.all(np.isfinite(kp), axis=2)
    seg = segments_from_keypoints(kp, T_W_Hs, model)
    seg = _mask_segments(seg, valid)
    global_motion = bool(recording.meta.get("keypoints", {}).get("frame", "world") != "wrist")
    if not global_motion:
        warnings.append(
            "keypoints are wrist-local: the hand's motion in the world is unknown, so there is"
            " no hand speed, no volume sweep rate and no breakpoints"
        )
    pivot = kp[:, 0].copy()
    return HandTrack(recording.t, "keypoints", model, T_W_Hs, kp, kv, seg, pivot, valid,
                     global_motion, tuple(warnings))  # fmt: skip


def _mask_segments(seg: HandSegments, frame_valid: np.ndarray) -> HandSegments:
    valid = seg.valid & frame_valid[:, None]
    return HandSegments(seg.a, seg.b, seg.radius, seg.palm, seg.palm_half_thickness, valid,
                        seg.pad, seg.lateral)  # fmt: skip
