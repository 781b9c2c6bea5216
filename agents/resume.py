"""What a robot may conclude about its peers right after a silence of its own.

A robot that ticked nothing for a while (frozen by SIGSTOP, starved, cut off) comes back to
peers' poses that are old and, if the world stepped on without it, to links that timed out
while it was away. Neither says that the peers are gone: for a short grace their poses count
as fresh, and when it was itself away, the tokens it knew before count as up while its links
are made again (docs/decisions.md, "A robot back from a freeze").
"""

from __future__ import annotations

from dataclasses import dataclass, field

RESUME_GAP_S = 0.5  # [s] wall clock without a tick: we may have been frozen or cut off
RESUME_GRACE_S = 1.0  # [s] wall clock after such a gap in which staleness proves nothing


@dataclass
class ResumeGrace:
    """The grace after a silence, for one robot. Not thread-safe but for `recalled`, which
    other threads may read (one attribute, replaced whole)."""

    nrid: int
    grace_s: float = RESUME_GRACE_S
    recalled: frozenset[int] = frozenset()  # tokens taken as up although not seen now
    _until: float = float("-inf")
    _alive_before: set[int] = field(default_factory=set)  # the tick's own set, not mutated
    _last_tick: int | None = None

    def begin(self, first_tick: int) -> None:
        """A tick after a silence is about to run on sensors from `first_tick` on. If the
        world's clock moved on meanwhile, this robot was away (the world waits for a live
        robot in lockstep), and the tokens up at its last tick are recalled."""
        if self._last_tick is not None and first_tick > self._last_tick + 1:
            self.recalled = frozenset(self._alive_before - {self.nrid})

    def start(self, now: float) -> None:
        """The grace runs from `now` [s, wall clock] (once the formation state is asked)."""
        self._until = now + self.grace_s

    def view(
        self, now: float, tick: int, alive: set[int], ages: dict[int, float]
    ) -> tuple[set[int], dict[int, float]]:
        """The tokens and pose ages [s] the tick at `now` acts on: in the grace, every pose as
        just heard and the recalled tokens up; after it, as seen."""
        if now < self._until:
            ages = dict.fromkeys(ages, 0.0)
            alive = alive | self.recalled
        elif self.recalled:
            self.recalled = frozenset()
        self._alive_before, self._last_tick = alive, tick
        return alive, ages
