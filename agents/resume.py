"""What a robot may conclude about its peers right after a silence of its own.

A robot that ticked nothing for a while (frozen by SIGSTOP, starved, cut off) comes back to
peers' poses that are old and, if the world stepped on without it, to links that timed out
while it was away. Neither says that the peers are gone: for a short grace their poses count
as fresh, and when it was itself away, the peers it knew before, and the members of the
formation state it was told is in force, count as up until their links are made again
(docs/decisions.md, "A robot back from a freeze").
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

RESUME_GAP_S = 0.5  # [s] wall clock without a tick: we may have been frozen or cut off
RESUME_GRACE_S = 1.0  # [s] wall clock after such a gap in which staleness proves nothing
# [s] wall clock in which a peer mesh forms: at start-up, or again after a robot was away.
# Zenoh's scouting re-sends its probe at most every 8 s, and gossip hands a returning peer's
# locators on as soon as one link is made; a peer not seen within this bound is gone.
MESH_FORM_S = 5.0


@dataclass
class ResumeGrace:
    """The grace after a silence, for one robot. Not thread-safe but for `recalled`, which
    other threads may read (one attribute, replaced whole)."""

    nrid: int
    grace_s: float = RESUME_GRACE_S
    mesh_s: float = MESH_FORM_S
    recalled: frozenset[int] = frozenset()  # peers taken as up although their token is not
    _until: float = float("-inf")
    _away: bool = False
    _recall_ends: dict[int, float] = field(default_factory=dict)  # nRID -> wall clock [s]
    _seen: set[int] = field(default_factory=set)  # recalled peers whose token came back
    _alive_before: set[int] = field(default_factory=set)  # the tick's own set, not mutated
    _last_tick: int | None = None
    _unsure: bool = False  # away or not is told by the tick after the first one (`begin`)
    _first_view: bool = False  # the next `view` is the first tick after the silence

    def begin(self, tick: int) -> None:
        """A tick after a silence is about to run on sensors up to `tick` (the newest of what
        came). If the world's clock moved on meanwhile, this robot was away (the world
        waits for a live robot in lockstep), and the tokens up at its last tick are recalled.
        If it did not, they are recalled for this tick still: the sensors may be the ones the
        world sent before it stopped waiting for us, kept by the socket while we were frozen,
        and then the next ones skip. The next tick tells (`view`)."""
        last = self._last_tick
        self._away = last is not None and tick > last + 1
        self._unsure = last is not None and not self._away
        self._recall_ends, self._seen = {}, set()
        keep = self._away or self._unsure
        self.recalled = frozenset(self._alive_before - {self.nrid}) if keep else frozenset()

    def start(self, now: float, members: Iterable[int] = ()) -> None:
        """The grace runs from `now` [s, wall clock], once the formation state in force has
        been asked for; `members` are its leader and robots. If this robot was away, they and
        the recalled peers stay up until their tokens are back (then for one more grace, for
        their poses to come) or the mesh had time to form without them."""
        self._until = now + self.grace_s
        self._first_view = True
        if self._away or self._unsure:
            peers = (set(self.recalled) | set(members)) - {self.nrid}
            self._recall_ends = dict.fromkeys(peers, now + self.mesh_s)
            self.recalled = frozenset(peers)

    def view(
        self, now: float, tick: int, alive: set[int], ages: dict[int, float]
    ) -> tuple[set[int], dict[int, float]]:
        """The tokens and pose ages [s] the tick at `now` acts on: in the grace, every pose as
        just heard; while a peer is recalled, its token up and its pose as just heard; after
        that, as seen."""
        if self._first_view:
            self._first_view = False
        elif self._unsure:
            self._unsure = False
            if tick == self._last_tick + 1:  # the world waited for us: tokens gone are gone
                self._recall_ends, self.recalled = {}, frozenset()
            else:
                self._away = True
        if self._recall_ends:
            ends = self._recall_ends
            for n in ends.keys() & alive - self._seen:  # its link is made: a last grace
                self._seen.add(n)
                ends[n] = max(self._until, now + self.grace_s)
            for n in [n for n, end in ends.items() if now >= end]:
                del ends[n]
            if len(ends) != len(self.recalled):
                self.recalled = frozenset(ends)
            alive = alive | self.recalled
            ages = {n: 0.0 if n in ends else age for n, age in ages.items()}
        elif self.recalled:
            self.recalled = frozenset()
        if now < self._until:
            ages = dict.fromkeys(ages, 0.0)
        self._alive_before, self._last_tick = alive, tick
        return alive, ages
