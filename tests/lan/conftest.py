"""Fixtures of the LAN tests: a `NetLab` torn down whatever happens, skipped when not root."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.lan.netlab import NetLab, lab_unavailable_reason


@pytest.fixture(scope="session")
def netns_available() -> None:
    reason = lab_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)


@pytest.fixture
def lab(netns_available: None) -> Iterator[NetLab]:
    netlab = NetLab()
    try:
        yield netlab
    finally:
        netlab.close()
