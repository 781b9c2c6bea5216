"""Topology and fallback (paper §3.2.2): re-attachment, leader succession, re-rooting."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from swarm.formation import FormationError, FormationMatrix, library_shape, min_slot_distance
from swarm.topology import (
    effective_leader,
    effective_offset,
    effective_tree,
    formation_leader,
    rerooted,
    successor,
)

SPACING_M = 1.3
ROBOTS = (1, 2, 3, 4, 5)


def losses(nrids, k):
    return [frozenset(c) for c in itertools.combinations(nrids, k)]


def check_fallback_invariants(matrix: FormationMatrix, live: frozenset[int]) -> None:
    """effective_tree is a tree of live robots rooted at the formation leader, its offsets
    compose to the original slots, and rerooted() is the same geometry as a valid matrix."""
    members = {n for n in matrix.nrids if n in live}
    tree = effective_tree(matrix, live)
    assert set(tree) == members
    root = formation_leader(matrix, live)
    assert [n for n, lead in tree.items() if lead == 0] == [root]
    assert all(lead == 0 or lead in members for lead in tree.values())  # no dead robot
    origin = matrix.slot(root)
    for nrid in tree:
        # Walk up to the root (no cycle: at most n steps), composing the offsets.
        pos = np.zeros(2)
        cur, steps = nrid, 0
        while tree[cur] != 0:
            l, phi = effective_offset(matrix, cur, tree[cur])
            assert l > 0
            pos += l * np.array([math.cos(phi), math.sin(phi)])
            cur, steps = tree[cur], steps + 1
            assert steps <= len(tree)
        assert cur == root
        np.testing.assert_allclose(pos, matrix.slot(nrid) - origin, atol=1e-9)
    new = rerooted(matrix, live)
    assert new.root == root
    assert set(new.nrids) == members
    for nrid in members:
        assert new.leader_of(nrid) == tree[nrid]
        np.testing.assert_allclose(new.slot(nrid) + origin, matrix.slot(nrid), atol=1e-9)


# -- succession ----------------------------------------------------------------------------


def test_successor_is_lowest_live_nrid():
    assert successor([5, 3, 4]) == 3
    assert successor(iter({9})) == 9
    assert successor([]) is None


def test_leader_loss_promotes_lowest_live_nrid():
    m = library_shape("triangle", 5, SPACING_M)
    assert formation_leader(m, set(ROBOTS)) == 1
    assert formation_leader(m, {2, 3, 4, 5}) == 2
    assert formation_leader(m, {3, 5}) == 3
    assert formation_leader(m, set()) is None


def test_root_keeps_leadership_while_live_even_if_not_lowest():
    m = library_shape("column", [3, 4, 7], SPACING_M).relabelled({3: 7, 7: 3})
    assert m.root == 7
    assert formation_leader(m, {3, 4, 7}) == 7
    assert effective_leader(m, 7, {3, 4, 7}) == 0


def test_robot_without_column_never_leads():
    m = library_shape("column", [2, 3, 4], SPACING_M)
    live = {1, 3, 4}  # nRID 1 came back but is not in this formation
    assert formation_leader(m, live) == 3
    assert effective_tree(m, live) == {3: 0, 4: 3}


def test_asking_robot_counts_itself_live():
    m = library_shape("column", 4, SPACING_M)
    # Robot 2's own live set lacks itself; it must still see itself as the new leader.
    assert effective_leader(m, 2, {3, 4}) == 0
    assert effective_leader(m, 3, {2, 3, 4}) == 2


# -- re-attachment -------------------------------------------------------------------------


def test_follower_reattaches_to_next_live_robot_up_its_chain():
    m = library_shape("column", 5, SPACING_M)
    assert effective_leader(m, 5, set(ROBOTS)) == 4
    assert effective_leader(m, 5, {1, 2, 5}) == 2
    assert effective_leader(m, 5, {1, 5}) == 1
    l, phi = effective_offset(m, 5, 2)
    assert l == pytest.approx(3 * SPACING_M)
    assert phi == pytest.approx(math.pi)


def test_exhausted_chain_attaches_to_new_formation_leader():
    m = library_shape("wedge", 5, SPACING_M)  # 2, 3 follow 1; 4 follows 2; 5 follows 3
    live = {2, 3, 5}
    tree = effective_tree(m, live)
    assert tree == {2: 0, 3: 2, 5: 3}
    l, phi = effective_offset(m, 3, 2)
    # slots 2 and 3 mirror each other at +-(pi - pi/4): 3 is 2 * 1.3 sin(pi/4) to 2's right.
    assert l == pytest.approx(2 * SPACING_M * math.sin(math.pi / 4))
    assert phi == pytest.approx(-math.pi / 2)


def test_triangle_leader_loss_reroots_on_robot_2():
    m = library_shape("triangle", 5, SPACING_M)  # every follower follows 1
    new = rerooted(m, {2, 3, 4, 5})
    assert new.root == 2
    assert [new.leader_of(n) for n in (3, 4, 5)] == [2, 2, 2]
    assert new.desired(3) == pytest.approx((2 * SPACING_M * math.sin(math.pi / 4), -math.pi / 2))
    np.testing.assert_allclose(new.slot(4), m.slot(4) - m.slot(2), atol=1e-12)


def test_offset_of_formation_leader_is_zero():
    m = library_shape("column", 3, SPACING_M)
    assert effective_offset(m, 1, 0) == (0.0, 0.0)


def test_rerooting_with_nobody_live_is_rejected():
    with pytest.raises(FormationError, match="no robot"):
        rerooted(library_shape("line", 3, SPACING_M), {9})


def test_no_loss_keeps_the_designated_tree():
    m = library_shape("wedge", 5, SPACING_M)
    assert effective_tree(m, set(ROBOTS)) == {n: m.leader_of(n) for n in ROBOTS}
    np.testing.assert_allclose(rerooted(m, set(ROBOTS)).columns(), m.columns(), atol=1e-12)


@pytest.mark.parametrize("shape", ["triangle", "column", "wedge", "line"])
@pytest.mark.parametrize("lost", losses(ROBOTS, 1) + losses(ROBOTS, 2), ids=sorted)
def test_every_single_and_double_loss_keeps_slots(shape, lost):
    m = library_shape(shape, 5, SPACING_M)
    check_fallback_invariants(m, frozenset(ROBOTS) - lost)


# -- random trees --------------------------------------------------------------------------


@st.composite
def formations_and_live_sets(draw):
    n = draw(st.integers(1, 8))
    nrids = draw(st.lists(st.integers(1, 30), min_size=n, max_size=n, unique=True))
    cols = [[nrids[0], 0, 0.0, 0.0]]
    for j in range(1, n):
        lead = nrids[draw(st.integers(0, j - 1))]  # an earlier column: always a tree
        l_d = draw(st.floats(0.2, 3.0))
        phi = draw(st.floats(-math.pi, math.pi))
        cols.append([nrids[j], lead, l_d, phi])
    order = draw(st.permutations(range(n)))
    try:
        m = FormationMatrix.from_columns([cols[k] for k in order])
    except FormationError as e:  # two robots in one slot: not a formation (test_formation.py)
        assume("share a slot" not in str(e))
        raise
    live = draw(st.sets(st.sampled_from(nrids), min_size=1))
    return m, frozenset(live)


@given(formations_and_live_sets())
def test_random_trees_and_losses_keep_slots(case):
    m, live = case
    assume(min_slot_distance(m) > 1e-6)  # two robots on one slot is not a formation
    check_fallback_invariants(m, live)


@given(
    st.lists(
        st.tuples(st.integers(1, 5), st.integers(1, 9), st.floats(0, 100)), min_size=1, max_size=12
    )
)
def test_formation_precedence_picks_highest_epoch_then_lowest_leader_then_newest(states):
    """Whatever the order of arrival, every robot ends up obeying the same state."""
    from types import SimpleNamespace

    from swarm.topology import supersedes

    msgs = [SimpleNamespace(epoch=e, leader=ld, t=t) for e, ld, t in states]
    cur = None
    for m in msgs:
        if supersedes(m, cur):
            cur = m
    best = max(msgs, key=lambda m: (m.epoch, -m.leader, m.t))
    assert (cur.epoch, cur.leader, cur.t) == (best.epoch, best.leader, best.t)
