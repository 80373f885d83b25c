"""transforms.check_transform: rigid transforms validated at a boundary, naming the value."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.errors import GrasptraceError
from grasptrace.transforms import check_transform, make_transform, rot_z


def test_a_rigid_transform_passes_as_a_float_copy():
    T = make_transform(rot_z(0.3), np.array([1.0, 2.0, 3.0]))
    out = check_transform(T.tolist(), name="x")
    np.testing.assert_array_equal(out, T)
    assert out.dtype == float and out is not T
    assert check_transform(T, batch=True).shape == (1, 4, 4)
    assert check_transform(np.stack([T, T]), batch=True).shape == (2, 4, 4)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("abc", "T_a_b: expected a 4x4 array of numbers"),
        (np.eye(3), r"T_a_b: expected a 4x4 matrix, found shape \(3, 3\)"),
        (np.full((4, 4), np.nan), "T_a_b: expected finite numbers"),
        (np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), r"last row must be \[0, 0, 0, 1\]"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "not a rotation"),  # a reflection
        (np.diag([1.0, 2.0, 1.0, 1.0]), "not a rotation"),  # a scaling
    ],
)
def test_what_is_not_a_rigid_transform_is_named(value, message):
    with pytest.raises(GrasptraceError, match=message):
        check_transform(value, name="T_a_b")


def test_a_batch_says_which_pose_is_wrong():
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[2, 0, 0] = 2.0
    with pytest.raises(
        GrasptraceError, match=r"poses: .*not a rotation.*\(1 of 3; first: index 2\)"
    ):
        check_transform(T, name="poses", batch=True)
    with pytest.raises(GrasptraceError, match="found shape"):
        check_transform(np.zeros((0, 4, 4)), name="poses", batch=True)
