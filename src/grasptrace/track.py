"""The hand over time in the world: keypoints, hand frames and segments for every frame.

Built from a :class:`~grasptrace.io.Recording` by the glove path (forward kinematics placed by
the tracker) or the keypoint path (hand frames from the keypoints themselves).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from grasptrace.hand import (
    TIP_INDICES,
    HandModel,
    HandSegments,
    glove_to_keypoints_H,
    hand_frames_from_keypoints,
    segments_from_glove,
    segments_from_keypoints,
)
from grasptrace.io import Recording
from grasptrace.transforms import apply_transform

__all__ = ["HandTrack", "hand_track"]

_FK_CHUNK = 65_536  # frames per forward-kinematics batch (memory only; results identical)


@dataclass(frozen=True)
class HandTrack:
    """The hand in the world over the uniform timeline.

    Segments are computed on demand (:meth:`segments_at`), for the frames a pass needs: the
    16 segments of every frame of a two-hour recording would take gigabytes.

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
    pivot_W : (n, 3) float
        The point the Pass-2 search rotates about: the tracker sensor (glove path) or the wrist.
    frame_valid : (n,) bool
        False in gaps or where the hand frame cannot be formed.
    global_motion : bool
        False for wrist-local keypoints (no motion of the hand in the world is known).
    glove_rad : (n, 18|22) float or None
        Glove angles (glove path), for exact segment frames.
    warnings : tuple of str
    """

    t: np.ndarray
    source: str
    model: HandModel
    T_W_Hs: np.ndarray
    keypoints_W: np.ndarray
    keypoint_valid: np.ndarray
    pivot_W: np.ndarray
    frame_valid: np.ndarray
    global_motion: bool
    glove_rad: np.ndarray | None = None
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

    def segments_at(self, frames: np.ndarray | slice | int) -> HandSegments:
        """The 16 hand segments in the world at some frames (invalid frames marked invalid).

        Parameters
        ----------
        frames : int, slice or (m,) int
            Frame indices.

        Returns
        -------
        HandSegments
            With m frames, in the order given.
        """
        idx = np.arange(self.n)[frames]
        idx = np.atleast_1d(idx)
        valid = self.frame_valid[idx]
        if self.glove_rad is not None:
            glove = np.nan_to_num(self.glove_rad[idx])  # gap frames are masked by frame_valid
            _, seg = segments_from_glove(glove, self.T_W_Hs[idx], self.model)
        else:
            seg = segments_from_keypoints(self.keypoints_W[idx], self.T_W_Hs[idx], self.model)
        return _mask_segments(seg, valid)

    def averaged_at(self, k: int, half_window: int) -> tuple[HandSegments, np.ndarray]:
        """The hand at frame k averaged over the valid frames k ± half_window.

        At a grasp the hand is still while the glove's noise is independent from sample to
        sample, so averaging a few frames gives a better hand for Pass 2 [ours]. Glove angles
        (or keypoints) and positions are averaged arithmetically, rotations by their chordal
        mean (the rotation nearest the summed matrices).

        Parameters
        ----------
        k : int
            The frame.
        half_window : int
            Frames on each side (0: frame k alone).

        Returns
        -------
        segments : HandSegments, n == 1, world frame
        pivot_W : (3,) float
        """
        idx = self._window(k, half_window)
        if idx is None:
            return self.segments_at(k), self.pivot_W[k]
        T, pivot = self.averaged_pose_at(k, half_window)
        if self.glove_rad is not None:
            glove = self.glove_rad[idx].mean(axis=0)[None]
            _, seg = segments_from_glove(glove, T[None], self.model)
        else:
            kp_win = self.keypoints_W[idx]
            seen = np.isfinite(kp_win).sum(axis=0)
            # mean over the frames where each keypoint was seen; never seen stays missing
            kp = np.where(seen > 0, np.nansum(kp_win, axis=0) / np.maximum(seen, 1), np.nan)[None]
            seg = segments_from_keypoints(kp, T[None], self.model)
        return seg, pivot

    def _window(self, k: int, half_window: int) -> np.ndarray | None:
        """The valid frames k ± half_window, or None when there are fewer than two."""
        lo, hi = max(0, k - half_window), min(self.n, k + half_window + 1)
        idx = np.arange(lo, hi)
        idx = idx[self.frame_valid[idx]]
        return None if half_window <= 0 or idx.size < 2 else idx

    def averaged_pose_at(self, k: int, half_window: int) -> tuple[np.ndarray, np.ndarray]:
        """The hand frame and the pivot at frame k averaged as in :meth:`averaged_at`.

        Returns
        -------
        T_W_H : (4, 4) float
        pivot_W : (3,) float, m
        """
        idx = self._window(k, half_window)
        if idx is None:
            return self.T_W_Hs[k].copy(), self.pivot_W[k].copy()
        T = np.eye(4)
        # the chordal L2 mean: the rotation nearest (Frobenius) the samples' mean matrix
        T[:3, :3] = Rotation.from_matrix(self.T_W_Hs[idx, :3, :3]).mean().as_matrix()
        T[:3, 3] = self.T_W_Hs[idx, :3, 3].mean(axis=0)
        return T, self.pivot_W[idx].mean(axis=0)

    @functools.cached_property
    def segments(self) -> HandSegments:
        """All frames' segments (convenient for short recordings; see :meth:`segments_at`)."""
        return self.segments_at(slice(None))


def hand_track(recording: Recording, *, prefer: str = "glove") -> HandTrack:
    """Hand keypoints and frames in the world for every frame of a recording.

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
        valid = recording.frame_valid.copy()
        # In chunks of frames: the kinematics' temporaries of a two-hour recording would
        # otherwise take more memory than the recording itself.
        n = recording.n
        kp = np.empty((n, 21, 3))
        for s in range(0, n, _FK_CHUNK):
            e = min(n, s + _FK_CHUNK)
            glove = np.nan_to_num(recording.glove_rad[s:e])
            kp[s:e] = apply_transform(recording.T_W_Hs[s:e], glove_to_keypoints_H(glove, model))
        kp[~valid] = np.nan
        kv = np.repeat(valid[:, None], 21, axis=1)
        pivot = recording.T_W_Rs[:, :3, 3].copy()
        return HandTrack(recording.t, "glove", model, recording.T_W_Hs, kp, kv, pivot, valid,
                         True, recording.glove_rad, tuple(warnings))  # fmt: skip
    kp = recording.keypoints_W
    T_W_Hs, ok = hand_frames_from_keypoints(kp, model.side)
    valid = recording.frame_valid & ok
    kv = np.all(np.isfinite(kp), axis=2)
    global_motion = bool(recording.meta.get("keypoints", {}).get("frame", "world") != "wrist")
    if not global_motion:
        warnings.append(
            "keypoints are wrist-local: the hand's motion in the world is unknown, so there is"
            " no hand speed, no volume sweep rate and no breakpoints"
        )
    pivot = kp[:, 0].copy()
    return HandTrack(recording.t, "keypoints", model, T_W_Hs, kp, kv, pivot, valid,
                     global_motion, None, tuple(warnings))  # fmt: skip


def _mask_segments(seg: HandSegments, frame_valid: np.ndarray) -> HandSegments:
    valid = seg.valid & frame_valid[:, None]
    return HandSegments(seg.a, seg.b, seg.radius, seg.palm, seg.palm_half_thickness, valid,
                        seg.pad, seg.lateral)  # fmt: skip
