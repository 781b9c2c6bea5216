"""A robot hears the poses it needs (agents.robot.PoseMailboxes), over real zenoh sessions."""

from __future__ import annotations

import time

import pytest

from agents.robot import POSE_KEEP_S, PoseMailboxes
from swarm.keys import Keys
from swarm.transport import free_tcp_port, local_options, open_session

TIMEOUT_S = 10.0
KEYS = Keys("mailboxes")


def _heard(boxes: PoseMailboxes, pubs: dict, want: set[int]) -> set[int]:
    """Put a pose on every key until every nRID in `want` has been heard (bounded); returns
    every nRID heard meanwhile."""
    heard: set[int] = set()
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline and not want <= heard:
        for n, pub in pubs.items():
            pub.put(str(n).encode())
        for sub in boxes.subscribers():
            while (s := sub.try_recv()) is not None:
                heard.add(int(s.payload.to_bytes()))
        time.sleep(0.01)  # put rate of the publishers, not synchronisation
    return heard


@pytest.mark.integration
def test_a_follower_hears_only_its_chain_and_a_leader_everybody() -> None:
    port = free_tcp_port()
    with (
        open_session(local_options(port, listen=True)) as others,
        open_session(local_options(port, listen=False)) as me,
    ):
        pubs = {n: others.declare_publisher(KEYS.pose(n)) for n in (1, 2, 3, 4)}
        boxes = PoseMailboxes(me, KEYS, 64)
        assert boxes.want(frozenset({1, 2}), 0.0, lambda: None) == set()
        heard = _heard(boxes, pubs, {1, 2})
        assert heard == {1, 2}  # 3 and 4 were published all along, never delivered

        # the chain changes: 3 is heard at once, 1 and 2 are kept for POSE_KEEP_S, then go
        assert boxes.want(frozenset({3}), 1.0, lambda: None) == set()
        assert _heard(boxes, pubs, {1, 2, 3}) == {1, 2, 3}
        drained = []
        assert boxes.want(frozenset({3}), 1.5 + POSE_KEEP_S, lambda: drained.append(1)) == {1, 2}
        assert drained  # what the going subscriptions held was handled first
        assert sorted(boxes.single) == [3]

        # next in line: everybody, and for good
        assert boxes.want(None, 20.0, lambda: None) == set()
        assert _heard(boxes, pubs, {1, 2, 3, 4}) == {1, 2, 3, 4}
        assert boxes.want(frozenset({3}), 40.0, lambda: None) == set()
        assert boxes.everybody is not None and not boxes.single
        boxes.close()
        assert boxes.subscribers() == []
