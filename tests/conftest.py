"""Shared test configuration."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from launcher.cpu_latency import cpu_latency_held


class SessionCpuLatency:
    """`swarm up`'s CPU latency request, held for the whole test session where allowed: the
    processes the tests start relay messages as a local run does, and on a VM whose idle
    vCPUs halt, each message would wake a cold core (docs/decisions.md). Timing is never
    asserted; this only shortens the suite. A test of the request itself lets it go for a
    while (`released`), since the kernel's target is the lowest of all requests held."""

    def __init__(self) -> None:
        self._stack = contextlib.ExitStack()
        self.held = False

    def hold(self) -> None:
        self.held = self._stack.enter_context(cpu_latency_held())

    def release(self) -> None:
        self._stack.close()
        self.held = False

    @contextlib.contextmanager
    def released(self) -> Iterator[None]:
        was = self.held
        self.release()
        try:
            yield
        finally:
            if was:
                self.hold()


@pytest.fixture(scope="session", autouse=True)
def session_cpu_latency() -> Iterator[SessionCpuLatency]:
    request = SessionCpuLatency()
    request.hold()
    try:
        yield request
    finally:
        request.release()
