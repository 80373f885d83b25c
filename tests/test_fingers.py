"""Tests of grasptrace.fingers: force directions, partitions, cohesive indices."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from grasptrace.contacts import Contact, ContactWeb, digit_of
from grasptrace.errors import ConfigError
from grasptrace.fingers import (
    FingersConfig,
    force_directions,
    set_partitions,
    virtual_fingers,
)
from grasptrace.hand import SEGMENT_NAMES


def make_web(normals: dict[str, tuple[float, float, float]]) -> ContactWeb:
    """A contact web with the given outward normals (positions are irrelevant to the groups)."""
    contacts = []
    touching = np.zeros(16, dtype=bool)
    for i, name in enumerate(SEGMENT_NAMES):
        if name in normals:
            n = np.asarray(normals[name], dtype=float)
            contacts.append(
                Contact(name, np.full(3, 0.01 * i), n / np.linalg.norm(n), 0.002, np.zeros(3))
            )
            touching[i] = True
    digits = {digit_of(c.segment) for c in contacts} - {None}
    n1 = sum(c.segment != "palm" for c in contacts)
    return ContactWeb(tuple(contacts), touching, len(digits), n1)


def planar(deg: float) -> tuple[float, float, float]:
    """Outward normal whose force direction (−normal) is at `deg` in the x–y plane."""
    r = math.radians(deg)
    return (-math.cos(r), -math.sin(r), 0.0)


def members(vf) -> list[tuple[str, ...]]:
    return [g.members for g in vf.groups]


def test_set_partitions_counts_are_stirling_sums():
    # S(5,1)+S(5,2)+S(5,3) = 1 + 15 + 25; the Bell number B5 = 52; S(4,1)+S(4,2) = 8.
    assert len(list(set_partitions(5, 3))) == 41
    assert len(list(set_partitions(5, 5))) == 52
    assert len(list(set_partitions(4, 2))) == 8
    assert list(set_partitions(0, 3)) == [()]
    assert list(set_partitions(1, 3)) == [(0,)]


def test_set_partitions_are_distinct_restricted_growth_strings_in_order():
    parts = list(set_partitions(5, 3))
    assert parts == sorted(parts)
    canonical = set()
    for p in parts:
        assert p[0] == 0 and max(p) < 3
        for i in range(1, len(p)):
            assert p[i] <= max(p[:i]) + 1
        canonical.add(frozenset(frozenset(i for i in range(5) if p[i] == g) for g in set(p)))
    assert len(canonical) == len(parts)
    # and nothing is missing: every labelling into <= 3 blocks maps onto one of them
    every = {
        frozenset(frozenset(i for i in range(5) if lab[i] == g) for g in set(lab))
        for lab in itertools.product(range(3), repeat=5)
    }
    assert every == canonical


def test_empty_web_has_no_groups_and_says_why():
    vf = virtual_fingers(make_web({}))
    assert vf.groups == ()
    assert vf.grasp_cohesive_index is None
    assert not vf.threshold_reached
    assert "no segment touches" in vf.warnings[0]
    assert vf.to_json() == {"virtual_fingers": [], "grasp_cohesive_index": None}


def test_force_direction_is_unit_mean_of_negated_normals():
    web = make_web({"thumb_prox": (0, 0, 1), "thumb_dist": (1, 0, 0), "index_dist": (-1, 0, 0)})
    units, dirs, warnings = force_directions(web)
    assert units == ("thumb", "index")
    np.testing.assert_allclose(dirs[0], -np.array([1, 0, 1]) / math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(dirs[1], [1, 0, 0], atol=1e-12)
    assert warnings == ()


def test_cancelling_normals_give_no_direction_and_a_warning():
    web = make_web({"index_prox": (0, 0, 1), "index_dist": (0, 0, -1), "thumb_dist": (1, 0, 0)})
    units, dirs, warnings = force_directions(web)
    np.testing.assert_array_equal(dirs[units.index("index")], np.zeros(3))
    assert len(warnings) == 1 and "index" in warnings[0]


def test_palm_alone():
    vf = virtual_fingers(make_web({"palm": (0, 0, -1)}))
    assert members(vf) == [("palm",)]
    assert vf.grasp_cohesive_index == pytest.approx(1.0)
    assert vf.threshold_reached


def test_opposed_thumb_and_fingers_make_two_groups():
    # One group would have index |(+1 - 4)/5| = 0.6 < 0.9: two groups, each fully cohesive.
    normals = {"thumb_dist": (1, 0, 0)}
    normals.update({f"{f}_dist": (-1, 0, 0) for f in ("index", "middle", "ring", "little")})
    vf = virtual_fingers(make_web(normals))
    assert members(vf) == [("thumb",), ("index", "middle", "ring", "little")]
    assert vf.grasp_cohesive_index == pytest.approx(1.0)
    assert [g.cohesive_index for g in vf.groups] == pytest.approx([1.0, 1.0])


def test_spread_below_threshold_splits_and_above_merges():
    # Two fingers at ±θ: one group's index is cos θ.
    close = virtual_fingers(make_web({"index_dist": planar(20), "middle_dist": planar(-20)}))
    assert members(close) == [("index", "middle")]
    assert close.grasp_cohesive_index == pytest.approx(math.cos(math.radians(20)))
    far = virtual_fingers(make_web({"index_dist": planar(30), "middle_dist": planar(-30)}))
    assert members(far) == [("index",), ("middle",)]
    assert far.grasp_cohesive_index == pytest.approx(1.0)
    # a lower threshold accepts cos 30° = 0.866 in one group
    lax = virtual_fingers(
        make_web({"index_dist": planar(30), "middle_dist": planar(-30)}),
        FingersConfig(min_cohesive_index=0.85),
    )
    assert members(lax) == [("index", "middle")]


def test_grasp_index_is_member_weighted_geometric_mean_with_palm_group():
    # palm group index 1 (one member), finger pair index cos 25°: (1 * c^2)^(1/3).
    web = make_web({"palm": (0, 0, -1), "index_dist": planar(25), "middle_dist": planar(-25)})
    vf = virtual_fingers(web)
    c = math.cos(math.radians(25))
    assert members(vf) == [("palm",), ("index", "middle")]
    assert vf.grasp_cohesive_index == pytest.approx(c ** (2 / 3), rel=1e-12)
    assert vf.groups[1].cohesive_index == pytest.approx(c, rel=1e-12)


def test_palm_stays_alone_even_when_aligned_with_a_digit():
    web = make_web({"palm": (0, 0, -1), "index_dist": (0, 0, -1)})
    vf = virtual_fingers(web)
    assert members(vf) == [("palm",), ("index",)]


def test_threshold_not_reached_keeps_best_three_groups_with_deterministic_tie_break():
    # Five digits at 72° steps. Best 3-grouping: a singleton and two adjacent pairs,
    # index (1 * cos36°^2 * cos36°^2)^(1/5) = cos36°^(4/5) = 0.844 < 0.9. Five rotations tie;
    # the first in restricted-growth order is {thumb, index}, {middle, ring}, {little}.
    digits = ("thumb", "index", "middle", "ring", "little")
    web = make_web({f"{d}_dist": planar(72 * k) for k, d in enumerate(digits)})
    vf = virtual_fingers(web)
    assert not vf.threshold_reached
    assert vf.grasp_cohesive_index == pytest.approx(math.cos(math.radians(36)) ** 0.8, rel=1e-9)
    assert members(vf) == [("thumb", "index"), ("middle", "ring"), ("little",)]
    assert any("no grouping" in w for w in vf.warnings)
    # the same input gives the same answer (no dependence on hashing or ordering)
    assert members(virtual_fingers(web)) == members(vf)


def test_max_groups_limits_the_search():
    normals = {"thumb_dist": (1, 0, 0), "index_dist": (-1, 0, 0), "middle_dist": (0, 1, 0)}
    three = virtual_fingers(make_web(normals))
    assert len(three.groups) == 3 and three.grasp_cohesive_index == pytest.approx(1.0)
    two = virtual_fingers(make_web(normals), FingersConfig(max_groups=2))
    assert len(two.groups) == 2 and not two.threshold_reached
    # best pair: the orthogonal middle with one of the opposed digits: |mean| = 1/√2
    assert two.grasp_cohesive_index == pytest.approx((0.5**0.5) ** (2 / 3), rel=1e-9)


def test_config_validation():
    with pytest.raises(ConfigError, match="min_cohesive_index"):
        FingersConfig(min_cohesive_index=1.5)
    with pytest.raises(ConfigError, match="max_groups"):
        FingersConfig(max_groups=0)
    with pytest.raises(ConfigError, match="no group for the digits"):
        virtual_fingers(
            make_web({"palm": (0, 0, -1), "index_dist": (0, 0, 1)}), FingersConfig(max_groups=1)
        )


def test_to_json_is_plain_strict_json():
    web = make_web({"palm": (0, 0, -1), "thumb_dist": (1, 0, 0), "index_dist": (-1, 0, 0)})
    out = virtual_fingers(web).to_json()
    text = json.dumps(out, allow_nan=False)
    back = json.loads(text)
    assert back["virtual_fingers"][0] == {"members": ["palm"], "cohesive_index": 1.0}
    assert type(out["grasp_cohesive_index"]) is float
    assert all(type(g["cohesive_index"]) is float for g in out["virtual_fingers"])
