"""Key expressions of the wire contract (DESIGN.md §5)."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.keys import Keys, nrid_from_key, validate_swarm_id


def test_keys_follow_the_wire_contract() -> None:
    k = Keys("lab")
    assert k.prefix == "swarm/lab"
    assert k.pose(3) == "swarm/lab/robot/3/pose"
    assert k.cmd(3) == "swarm/lab/robot/3/cmd"
    assert k.sensors(3) == "swarm/lab/robot/3/sensors"
    assert k.alive(3) == "swarm/lab/robot/3/alive"
    assert k.formation == "swarm/lab/formation"
    assert k.clock == "swarm/lab/world/clock"
    assert k.truth == "swarm/lab/world/truth"
    assert k.mission == "swarm/lab/world/mission"
    assert k.events == "swarm/lab/events"
    assert k.all_poses == "swarm/lab/robot/*/pose"
    assert k.all_alive == "swarm/lab/robot/*/alive"
    assert k.all_cmds == "swarm/lab/robot/*/cmd"


def test_default_swarm_id_is_default() -> None:
    assert Keys().pose(1) == "swarm/default/robot/1/pose"


def test_keys_are_immutable() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        Keys().swarm_id = "other"  # type: ignore[misc]


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a#", "what?", "a b", "tab\t", "nl\n", 7])
def test_invalid_swarm_id_is_rejected(bad: object) -> None:
    with pytest.raises(ValueError, match="swarm id"):
        validate_swarm_id(bad)
    with pytest.raises(ValueError, match="swarm id"):
        Keys(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("good", ["default", "lab-2", "a.b_c", "X1", "robot"])
def test_valid_swarm_id_is_returned(good: str) -> None:
    assert validate_swarm_id(good) == good


@pytest.mark.parametrize("bad", [0, -1, 65536, True, 1.0, "3"])
def test_robot_keys_reject_bad_nrids(bad: object) -> None:
    with pytest.raises(ValueError, match="nRID"):
        Keys().pose(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("key", "nrid"),
    [
        ("swarm/default/robot/7/pose", 7),
        ("swarm/default/robot/65535/alive", 65535),
        ("swarm/robot/robot/2/cmd", 2),  # a swarm called "robot"
        ("swarm/x/robot/5", 5),
        ("robot/4/pose", 4),
        ("swarm/default/robot/0/pose", None),
        ("swarm/default/robot/65536/pose", None),
        ("swarm/default/robot/07/pose", None),
        ("swarm/default/robot/+7/pose", None),
        ("swarm/default/robot/*/pose", None),
        ("swarm/default/robot/٣/pose", None),  # non-ASCII digit
        ("swarm/default/formation", None),
        ("swarm/default/world/clock", None),
        ("swarm/default", None),
        ("", None),
        ("other/default/robot/3/pose", None),
    ],
)
def test_nrid_from_key(key: str, nrid: int | None) -> None:
    assert nrid_from_key(key) == nrid


@settings(max_examples=300, deadline=None)
@given(
    swarm_id=st.text(st.characters(categories=["L", "N"], include_characters="-_."), min_size=1),
    nrid=st.integers(1, 65535),
)
def test_nrid_round_trips_through_every_robot_key(swarm_id: str, nrid: int) -> None:
    k = Keys(swarm_id)
    for key in (k.pose(nrid), k.cmd(nrid), k.sensors(nrid), k.alive(nrid)):
        assert nrid_from_key(key) == nrid
    for key in (k.formation, k.clock, k.truth, k.events, k.mission):
        assert nrid_from_key(key) is None


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_nrid_from_key_never_raises(key: str) -> None:
    n = nrid_from_key(key)
    assert n is None or 1 <= n <= 65535


def test_nrid_from_key_remembers_a_bounded_number_of_keys() -> None:
    """A stranger's flood of new keys cannot grow the cache: old keys are pushed out, and
    every answer stays right."""
    from swarm.keys import KEY_CACHE

    for n in range(1, KEY_CACHE + 200):
        assert nrid_from_key(f"swarm/flood/robot/{n}/pose") == n
    assert nrid_from_key.cache_info().currsize <= KEY_CACHE
    assert nrid_from_key("swarm/default/robot/7/pose") == 7
    assert nrid_from_key("swarm/flood/robot/1/pose") == 1
