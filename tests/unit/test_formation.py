"""Formation matrix validation, slots, re-rooting, library and widths (eq. 19-24, 31-32)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from swarm.formation import (
    SHAPES,
    FormationError,
    FormationMatrix,
    formation_width,
    lateral_spread,
    library_shape,
    min_scale,
    min_slot_distance,
    threshold_ratio,
)

D_R_PRIME = 1.0  # d_r 0.4 + 2 * l_s 0.3


def test_paper_triangle_lateral_spread():
    m = library_shape("triangle", 5, 1.3)
    assert lateral_spread(m) == pytest.approx(3.677, abs=1e-3)
    assert formation_width(m, D_R_PRIME) == pytest.approx(4.677, abs=1e-3)
    assert [m.desired(j) for j in (2, 4)] == [(1.3, 3 * math.pi / 4), (2.6, 3 * math.pi / 4)]


def test_paper_triangle_thresholds():
    m = library_shape("triangle", 5, 1.3)
    assert min_slot_distance(m) == pytest.approx(1.3)
    assert min_scale(m, D_R_PRIME) == pytest.approx(1 / 1.3)
    assert threshold_ratio(m, D_R_PRIME) == pytest.approx((3.677 / 1.3 + 1) / 4.677, abs=1e-3)


# Expected lateral spread W_c / spacing, and the minimal slot distance / spacing, per shape.
def _expected(shape, n):
    half = (n - 1) // 2 + ((n - 1) % 2)  # robots on the +y side
    minus = (n - 1) // 2  # robots on the -y side
    s = math.sin(math.pi / 4)
    if shape == "column":
        return 0.0, 1.0
    if shape == "line":
        return half + minus, 1.0
    if shape in ("wedge", "triangle"):
        return (half + minus) * s, 1.0
    raise AssertionError(shape)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("n", range(2, 10))
def test_library_widths_table(shape, n):
    m = library_shape(shape, n, 1.0)
    spread, dmin = _expected(shape, n)
    assert m.n == n and m.root == 1
    assert lateral_spread(m) == pytest.approx(spread, abs=1e-9)
    assert min_slot_distance(m) == pytest.approx(dmin, abs=1e-9)
    # Every slot is behind or beside the leader (nobody drives ahead of it).
    assert np.all(m.slots()[:, 0] <= 1e-9)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("n", range(2, 10))
def test_library_topology_table(shape, n):
    m = library_shape(shape, n, 1.0)
    for j in range(2, n + 1):
        expected_leader = {
            "column": j - 1,
            "line": 1 if j <= 3 else j - 2,
            "wedge": 1 if j <= 3 else j - 2,
            "triangle": 1,
        }[shape]
        assert m.leader_of(j) == expected_leader


def test_library_single_robot():
    m = library_shape("wedge", 1, 1.0)
    assert m.columns() == [[1, 0, 0.0, 0.0]]
    assert lateral_spread(m) == 0.0


def test_library_relabels_live_set_lowest_is_root():
    m = library_shape("column", [5, 2, 4], 1.0)
    assert m.root == 2 and m.leader_of(4) == 2 and m.leader_of(5) == 4


@pytest.mark.parametrize(
    ("columns", "fragment"),
    [
        ([[1, 0, 0, 0], [1, 1, 1.0, 3.14]], "column 1: duplicate nRID 1"),
        ([[1, 0, 0, 0], [2, 7, 1.0, 3.14]], "column 1: leader 7 of nRID 2 names no column"),
        ([[1, 0, 0, 0], [2, 3, 1.0, 3.14], [3, 2, 1.0, 3.14]], "column 1: nRID 2 is on a leader"),
        ([[1, 0, 0, 0], [2, 1, 0.0, 3.14]], "column 1: l_d must be > 0"),
        ([[1, 0, 0, 0], [2, 1, -1.0, 3.14]], "column 1: l_d must be > 0"),
        ([[1, 0, 0, 0], [2, 1, float("nan"), 3.14]], "column 1: non-finite"),
        ([[1, 0, 0, 0], [2, 1, 1.0, float("inf")]], "column 1: non-finite"),
        ([[1, 0, 0, 0], [2, 0, 0, 0]], "exactly one root"),
        ([[1, 0, 0, 0], [2, 2, 1.0, 0.0]], "column 1: nRID 2 follows itself"),
        ([[1, 0, 0, 0], [2, 1, 1.0]], "column 1: expected 4 numbers"),
        ([[1, 0, 0, 0], [2.5, 1, 1.0, 0.0]], "column 1: nRID and leader must be integers"),
        ([[1, 0, 0, 0], [2, 1, "x", 0.0]], "column 1: expected numbers"),
        ([[1, 0, 0, 0], [2, 1, 1.0, 0.5], [3, 1, 1.0, 0.5]], "nRIDs 2 and 3 share a slot"),
        ([[1, 0, 0, 0], [2, 1, 1.0, 0.0], [3, 2, 1.0, math.pi]], "nRIDs 1 and 3 share a slot"),
        ([[0, 0, 0, 0]], "column 0: nRID must be >= 1"),
        ([[1, 0, 0.5, 0]], "column 0: the root must be"),
        ([], "at least one column"),
    ],
)
def test_invalid_matrix_is_rejected_naming_the_column(columns, fragment):
    with pytest.raises(FormationError, match=None) as err:
        FormationMatrix.from_columns(columns)
    assert fragment in str(err.value)


def test_matrix_is_immutable():
    m = library_shape("triangle", 3, 1.0)
    with pytest.raises(AttributeError):
        m.nrids = (9,)  # type: ignore[misc]
    with pytest.raises(ValueError):
        m.slots()[0, 0] = 5.0


def test_paper_explicit_matrix_slots():
    # The paper's [2 1 1.3 pi/4] from the rear axis is our (1.3, 3 pi / 4).
    m = FormationMatrix.from_columns([[1, 0, 0, 0], [2, 1, 1.3, 3 * math.pi / 4]])
    assert np.allclose(m.slot(2), [-1.3 / math.sqrt(2), 1.3 / math.sqrt(2)])


@st.composite
def random_trees(draw):
    n = draw(st.integers(1, 9))
    ids = draw(st.permutations(range(1, 20)))[:n]
    cols = [[ids[0], 0, 0.0, 0.0]]
    for k in range(1, n):
        lead = ids[draw(st.integers(0, k - 1))]
        cols.append([ids[k], lead, draw(st.floats(0.1, 5)), draw(st.floats(-math.pi, math.pi))])
    return distinct_slots(cols)


def distinct_slots(cols: list[list[float]]) -> FormationMatrix:
    """The matrix of `cols`; a draw that sends two robots to one slot is not a formation
    (`test_two_robots_in_one_slot_are_rejected`) and is discarded."""
    try:
        return FormationMatrix.from_columns(cols)
    except FormationError as e:
        assume("share a slot" not in str(e))
        raise


@given(random_trees(), st.data())
def test_two_robots_in_one_slot_are_rejected(m, data):
    """A column that repeats another's leader and offset, or retraces its leader's, is refused."""
    assume(len(m.nrids) >= 2)
    cols = [list(c) for c in m.columns()]
    j = data.draw(st.sampled_from([k for k, c in enumerate(cols) if c[1] != 0]))
    new_id = max(m.nrids) + 1
    twin = [new_id, *cols[j][1:]]
    with pytest.raises(FormationError, match=f"nRIDs {cols[j][0]} and {new_id} share a slot"):
        FormationMatrix.from_columns([*cols, twin])


@given(random_trees(), st.data())
def test_offset_recomposes_slots_from_any_reference(m, data):
    ref = data.draw(st.sampled_from(m.nrids))
    for j in m.nrids:
        l, phi = m.offset(j, ref)
        p = m.slot(ref) + l * np.array([math.cos(phi), math.sin(phi)])
        assert np.allclose(p, m.slot(j), atol=1e-9)


@given(random_trees(), st.floats(0.1, 3))
def test_scaling_scales_slots_and_keeps_bearings(m, s):
    scaled = m.scaled(s)
    assert np.allclose(scaled.slots(), m.slots() * s, atol=1e-9)
    assert scaled.bearings == m.bearings
    assert lateral_spread(scaled) == pytest.approx(lateral_spread(m) * s, abs=1e-9)


@given(random_trees())
def test_from_slots_round_trip(m):
    back = FormationMatrix.from_slots(m.slot_map(), dict(zip(m.nrids, m.leaders, strict=True)))
    for j in m.nrids:
        assert np.allclose(back.slot(j), m.slot(j), atol=1e-9)


@given(random_trees())
def test_columns_round_trip(m):
    assert FormationMatrix.from_columns(m.columns()) == m


def test_chain_walks_to_root():
    m = library_shape("column", 4, 1.0)
    assert m.chain(4) == [3, 2, 1]
    assert m.chain(1) == []


def test_unknown_shape_and_bad_spacing():
    with pytest.raises(FormationError, match="unknown formation shape 'star'"):
        library_shape("star", 3, 1.0)
    with pytest.raises(FormationError, match="spacing must be a positive"):
        library_shape("line", 3, 0.0)


@given(random_trees(), st.floats(0.1, 3))
def test_the_spread_and_smallest_gap_kept_with_a_matrix_are_those_of_its_slots(m, s):
    """Both are computed once, when the matrix is made (the strategy asks every tick); they
    must be what the slots say, for scaled and relabelled copies too. (A shrink can bring two
    slots closer than SLOT_GAP_MIN_M: no formation, `scaled` refuses it, and the draw goes.)"""
    try:
        shrunk = m.scaled(s)
    except FormationError as e:
        assume("share a slot" not in str(e))
        raise
    for mat in (m, shrunk, m.relabelled({n: n + 100 for n in m.nrids})):
        slots = mat.slots()
        assert lateral_spread(mat) == float(slots[:, 1].max() - slots[:, 1].min())
        gaps = [
            math.dist(slots[i], slots[j])
            for i in range(len(slots))
            for j in range(i + 1, len(slots))
        ]
        assert min_slot_distance(mat) == pytest.approx(min(gaps, default=math.inf), rel=1e-12)


@given(random_trees(), st.data())
def test_offsets_and_chains_asked_again_are_those_of_a_fresh_matrix(m, data):
    """`offset` and `chain` remember their answers per matrix: asked twice, and after a caller
    changed the list it got, they answer what a new copy of the matrix computes."""
    ref = data.draw(st.sampled_from(m.nrids))
    fresh = FormationMatrix.from_columns(m.columns())
    for j in m.nrids:
        first = m.chain(j)
        first.append(-1)  # a caller's list is its own
        assert m.chain(j) == fresh.chain(j)
        assert m.offset(j, ref) == m.offset(j, ref) == fresh.offset(j, ref)
    scaled = m.scaled(2.0)
    for j in m.nrids:  # a derived matrix answers for itself, not from its origin's memo
        assert scaled.offset(j, ref)[0] == pytest.approx(2.0 * m.offset(j, ref)[0], abs=1e-9)
