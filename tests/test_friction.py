"""Friction cones and the weight test (grasptrace.friction): analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.friction import bears_weight, cone_edges

UP = np.array([0.0, 0.0, 1.0])


def test_cone_edges_lie_on_the_cone():
    n = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 0.0]])
    E = cone_edges(n, friction=0.5, edges=8)
    assert E.shape == (2, 8, 3)
    u = n / np.linalg.norm(n, axis=1, keepdims=True)
    normal_part = -np.einsum("kej,kj->ke", E, u)
    np.testing.assert_allclose(normal_part, 1.0, atol=1e-12)  # unit inward component
    tangential = np.linalg.norm(E + normal_part[..., None] * u[:, None], axis=2)
    np.testing.assert_allclose(tangential, 0.5, atol=1e-12)  # mu times a unit tangent
    # evenly spread: the 8 tangents sum to zero
    np.testing.assert_allclose((E + u[:, None]).sum(axis=1), 0.0, atol=1e-12)


def test_two_opposed_side_contacts_hold_by_friction():
    # thumb and finger squeezing a block's two side faces: each cone reaches atan(mu) above
    # the horizontal, together they can push straight up
    n = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]
    assert bears_weight(n, UP, friction=0.5)
    assert bears_weight(n, UP, friction=0.1)
    assert not bears_weight(n, UP, friction=0.0)  # no friction, no lift


def test_one_side_contact_or_a_push_from_above_cannot_hold():
    assert not bears_weight([[1.0, 0.0, 0.0]], UP, friction=1.0)
    assert not bears_weight([[0.0, 0.0, 1.0]], UP, friction=1.0)  # pressing on the top face
    assert not bears_weight(np.zeros((0, 3)), UP, friction=1.0)


def test_a_top_and_a_side_contact_cannot_hold_with_the_friction_of_skin():
    # thumb on the top face, finger on a side face: for mu <= 1 the side's push cannot be
    # balanced by the top's friction while the top's push is lifted by the side's; at mu = 3
    # (a = 3/8 at the side, b = 1/8 on top) it could
    n = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    for mu in (0.5, 0.9, 1.0 - 1e-6):
        assert not bears_weight(n, UP, friction=mu)
    assert bears_weight(n, UP, friction=3.0)


def test_a_hook_under_a_handle_holds():
    # fingers curled under a handle: its underside faces down, the fingers push up
    assert bears_weight([[0.0, 0.0, -1.0], [0.0, 0.3, -1.0]], UP, friction=0.0)


@pytest.mark.parametrize(("half_arc_deg", "mu", "holds"),
                         [(60.0, 0.5, False), (60.0, 1.0, True), (80.0, 0.5, True),
                          (40.0, 1.0, False), (100.0, 0.0, False)])  # fmt: skip
def test_contacts_on_an_arc_of_a_can_hold_when_their_cones_span_a_half_turn(
    half_arc_deg, mu, holds
):
    # contacts on a vertical can spread over +-half_arc about one side: their horizontal
    # forces balance, and friction lifts, only when the arc plus the cones' 2 atan(mu)
    # exceeds a half turn (and mu > 0 to lift at all)
    a = np.radians(np.linspace(-half_arc_deg, half_arc_deg, 7))
    n = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    span = 2 * half_arc_deg + 2 * np.degrees(np.arctan(mu))
    assert (span > 180.0 and mu > 0) or not holds
    assert bears_weight(n, UP, friction=mu) is holds
