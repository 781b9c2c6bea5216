"""Topology and fallback: who follows whom when robots are lost (paper §3.2.2; DESIGN.md §4).

A follower tracks its designated leader while that leader is live; otherwise the next live
robot up its leader chain, and the formation leader when the chain is exhausted. When the
formation leader is lost, the live robot with the lowest nRID takes over. Offsets always come
from the original slots, so every survivor keeps its place relative to the new root.

Only robots that have a column in the matrix count: a robot that comes back without a column
joins as a follower through a new formation state, it never takes a role here.
"""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Set as AbstractSet
from typing import Protocol

from swarm.formation import FormationError, FormationMatrix


def successor(live: Iterable[int]) -> int | None:
    """The robot that takes over the leader role: the lowest live nRID (None if none is live).

    >>> successor({4, 2, 7}), successor([])
    (2, None)
    """
    return min(live, default=None)


def _live_members(matrix: FormationMatrix, live: AbstractSet[int]) -> set[int]:
    return {n for n in matrix.nrids if n in live}


def formation_leader(matrix: FormationMatrix, live: AbstractSet[int]) -> int | None:
    """The live formation leader: the matrix root if live, else the lowest live member.

    >>> from swarm.formation import library_shape
    >>> m = library_shape("column", 5, 1.0)
    >>> formation_leader(m, {1, 3}), formation_leader(m, {3, 5}), formation_leader(m, set())
    (1, 3, None)
    """
    if matrix.root in live:
        return matrix.root
    return successor(_live_members(matrix, live))


def effective_leader(matrix: FormationMatrix, nrid: int, live: AbstractSet[int]) -> int:
    """nRID that `nrid` must track now (0 if `nrid` is the formation leader).

    The first live robot up `nrid`'s designated leader chain; if the chain is exhausted (the
    root is lost too), the formation leader. `nrid` itself counts as live: a robot that asks
    is alive, and so it agrees with the others' view of the live set.

    >>> from swarm.formation import library_shape
    >>> m = library_shape("column", 5, 1.0)
    >>> [effective_leader(m, 4, live) for live in ({1, 2, 4}, {1, 4}, {3, 4}, {4, 5})]
    [2, 1, 3, 0]
    """
    alive = set(live) | {nrid}
    lead = formation_leader(matrix, alive)
    if nrid == lead:
        return 0
    for up in matrix.chain(nrid):
        if up in alive:
            return up
    if lead is None:  # unreachable: nrid has a column (chain() checked) and counts as live
        raise FormationError(f"no formation leader for nRID {nrid}")
    return lead


def effective_tree(matrix: FormationMatrix, live: AbstractSet[int]) -> dict[int, int]:
    """Effective leader of every live robot of the matrix (0 for the formation leader).

    The result is a tree rooted at `formation_leader(matrix, live)`: every edge goes either up
    the original tree or to the new root.

    >>> from swarm.formation import library_shape
    >>> effective_tree(library_shape("column", 4, 1.0), {2, 4})
    {2: 0, 4: 2}
    """
    return {n: effective_leader(matrix, n, live) for n in matrix.nrids if n in live}


def effective_offset(matrix: FormationMatrix, nrid: int, leader: int) -> tuple[float, float]:
    """Offset (l [m], phi [rad]) of `nrid` from `leader`, from the original slots.

    (0, 0) when `leader` is 0 (the formation leader has no offset).

    >>> from swarm.formation import library_shape
    >>> l, phi = effective_offset(library_shape("column", 4, 1.0), 4, 2)
    >>> round(l, 9), round(phi, 9)
    (2.0, 3.141592654)
    """
    if leader == 0:
        return 0.0, 0.0
    return matrix.offset(nrid, leader)


def rerooted(matrix: FormationMatrix, live: AbstractSet[int]) -> FormationMatrix:
    """Formation matrix over the live robots only, rooted at the formation leader.

    Its leader relation is `effective_tree` and its offsets come from the original slots, so
    every survivor keeps its original slot relative to the new root (slots are translated so
    the new root sits at the origin; the formation frame keeps its orientation). Raises
    `FormationError` when no robot of the matrix is live.

    >>> from swarm.formation import library_shape
    >>> m = rerooted(library_shape("column", 4, 1.0), {2, 4})
    >>> m.columns()
    [[2, 0, 0.0, 0.0], [4, 2, 2.0, 3.141592653589793]]
    """
    tree = effective_tree(matrix, live)
    if not tree:
        raise FormationError("re-rooting: no robot of the formation is live")
    root = next(n for n, lead in tree.items() if lead == 0)
    origin = matrix.slot(root)
    slots = {n: (matrix.slot(n) - origin).tolist() for n in tree}
    return FormationMatrix.from_slots(slots, tree)


class FormationState(Protocol):
    """What precedence needs of a formation state (swarm.messages.FormationMsg has it)."""

    epoch: int
    leader: int
    t: float


def supersedes(new: FormationState, cur: FormationState | None) -> bool:
    """Whether every robot must obey `new` over `cur` (DESIGN.md §4): the highest epoch wins;
    at equal epochs the lowest leader nRID; from the same leader, the newest (or as new).

    >>> from types import SimpleNamespace as S
    >>> supersedes(S(epoch=2, leader=5, t=0.0), S(epoch=1, leader=1, t=9.0))
    True
    >>> supersedes(S(epoch=2, leader=5, t=9.0), S(epoch=2, leader=3, t=0.0))
    False
    """
    if cur is None:
        return True
    if new.epoch != cur.epoch:
        return new.epoch > cur.epoch
    if new.leader != cur.leader:
        return new.leader < cur.leader
    return new.t >= cur.t
