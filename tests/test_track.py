"""Tests of the hand track: on-demand segments and the averaged hand at a grasp frame."""

from __future__ import annotations

import numpy as np
from bundle_factory import make_bundle

from grasptrace.hand import segments_from_glove
from grasptrace.io import load_recording
from grasptrace.track import hand_track


def test_segments_at_equal_all_frames(tmp_path):
    track = hand_track(load_recording(make_bundle(tmp_path / "b")))
    full = track.segments
    part = track.segments_at(np.array([3, 7]))
    assert np.array_equal(part.a, full.a[[3, 7]]) and np.array_equal(part.palm, full.palm[[3, 7]])
    assert track.segments_at(5).n == 1


def test_averaged_hand_is_mean_glove_and_chordal_mean_rotation(tmp_path):
    track = hand_track(load_recording(make_bundle(tmp_path / "b")))
    k, h = 20, 3
    seg, pivot = track.averaged_at(k, h)
    idx = np.arange(k - h, k + h + 1)
    # The bundle's hand turns steadily about z: the chordal mean of symmetric samples is the
    # middle frame's rotation, the positions' mean is the middle position.
    T = track.T_W_Hs[k].copy()
    T[:3, 3] = track.T_W_Hs[idx, :3, 3].mean(axis=0)
    _, expected = segments_from_glove(track.glove_rad[idx].mean(axis=0)[None], T[None],
                                      track.model)  # fmt: skip
    assert np.allclose(seg.a, expected.a, atol=1e-9)
    assert np.allclose(pivot, track.pivot_W[idx].mean(axis=0))
    single, p0 = track.averaged_at(k, 0)
    assert np.array_equal(single.a, track.segments_at(k).a) and np.array_equal(p0, track.pivot_W[k])
