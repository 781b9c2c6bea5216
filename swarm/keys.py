"""Zenoh key expressions of the wire contract (DESIGN.md §5), all under ``swarm/<swarm-id>/``.

>>> k = Keys("demo")
>>> k.pose(3)
'swarm/demo/robot/3/pose'
>>> k.all_poses
'swarm/demo/robot/*/pose'
>>> nrid_from_key(k.alive(12))
12
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

NRID_MAX = 65535
KEY_CACHE = 4096  # keys whose nRID `nrid_from_key` remembers
SWARM_ID_MAX_LEN = 128
_FORBIDDEN = frozenset("/*$#?")


def validate_swarm_id(s: object) -> str:
    """Return `s` if it can be one key-expression chunk; raise ValueError saying why not.

    >>> validate_swarm_id("lab-2")
    'lab-2'
    >>> validate_swarm_id("a/b")
    Traceback (most recent call last):
    ...
    ValueError: swarm id 'a/b': must not contain '/'
    """
    if not isinstance(s, str):
        raise ValueError(f"swarm id must be a string, got {type(s).__name__}")
    if not s:
        raise ValueError("swarm id must not be empty")
    if len(s) > SWARM_ID_MAX_LEN:
        raise ValueError(f"swarm id {s[:20]!r}...: longer than {SWARM_ID_MAX_LEN} characters")
    for ch in s:
        if ch in _FORBIDDEN:
            raise ValueError(f"swarm id {s!r}: must not contain {ch!r}")
        if ch.isspace() or not ch.isprintable():
            raise ValueError(f"swarm id {s!r}: must not contain whitespace or control characters")
    return s


@dataclass(frozen=True)
class Keys:
    """Key expressions of one swarm (several swarms can share one network)."""

    swarm_id: str = "default"

    def __post_init__(self) -> None:
        validate_swarm_id(self.swarm_id)

    @property
    def prefix(self) -> str:
        return f"swarm/{self.swarm_id}"

    def robot(self, nrid: int) -> str:
        """Prefix of one robot's keys: swarm/<id>/robot/<nrid>."""
        if isinstance(nrid, bool) or not isinstance(nrid, int) or not 1 <= nrid <= NRID_MAX:
            raise ValueError(f"nRID must be an integer in 1..{NRID_MAX}, got {nrid!r}")
        return f"{self.prefix}/robot/{nrid}"

    def pose(self, nrid: int) -> str:
        return f"{self.robot(nrid)}/pose"

    def cmd(self, nrid: int) -> str:
        return f"{self.robot(nrid)}/cmd"

    def sensors(self, nrid: int) -> str:
        return f"{self.robot(nrid)}/sensors"

    def alive(self, nrid: int) -> str:
        """Liveliness token key of a robot process."""
        return f"{self.robot(nrid)}/alive"

    @property
    def formation(self) -> str:
        """Formation state: published by the leader, and its queryable for late joiners."""
        return f"{self.prefix}/formation"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/world/clock"

    @property
    def truth(self) -> str:
        return f"{self.prefix}/world/truth"

    @property
    def mission(self) -> str:
        """The world's queryable serving the mission (MissionMsg)."""
        return f"{self.prefix}/world/mission"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def all_poses(self) -> str:
        return f"{self.prefix}/robot/*/pose"

    @property
    def all_alive(self) -> str:
        return f"{self.prefix}/robot/*/alive"

    @property
    def all_cmds(self) -> str:
        return f"{self.prefix}/robot/*/cmd"


@functools.lru_cache(maxsize=KEY_CACHE)
def nrid_from_key(key: str) -> int | None:
    """nRID of a ``[swarm/<id>/]robot/<n>[/...]`` key, None if `key` is not such a key.

    Remembered for the last KEY_CACHE keys: every pose, command and token a process receives
    asks it of one of a few keys (a stranger's flood of new keys only pushes out old ones).

    >>> nrid_from_key("swarm/default/robot/7/pose"), nrid_from_key("swarm/default/formation")
    (7, None)
    """
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[0] == "swarm" and parts[2] == "robot":
        chunk = parts[3]
    elif len(parts) >= 2 and parts[0] == "robot":
        chunk = parts[1]
    else:
        return None
    # canonical decimal only: no sign, no leading zero, no unicode digits
    if not (chunk.isascii() and chunk.isdigit()) or chunk.startswith("0") or len(chunk) > 5:
        return None
    n = int(chunk)
    return n if 1 <= n <= NRID_MAX else None
