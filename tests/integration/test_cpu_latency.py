"""`swarm up` holds a 0 µs CPU latency request while the run lasts (launcher.cpu_latency)."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest

from launcher.cpu_latency import DEVICE, cpu_latency_held

pytestmark = pytest.mark.timeout(30)


def _current(device: Path = DEVICE) -> int:
    """The kernel's aggregate CPU latency target [µs] (reading the device gives it)."""
    with open(device, "rb") as f:
        return struct.unpack("i", f.read(4))[0]


def test_the_request_is_written_and_closed_with_the_block(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    fds_before = set(os.listdir("/proc/self/fd"))
    with cpu_latency_held(device=device, latency_us=0) as held:
        assert held
        assert device.read_bytes() == struct.pack("i", 0)
        assert len(set(os.listdir("/proc/self/fd")) - fds_before) == 1  # held open ...
    assert set(os.listdir("/proc/self/fd")) <= fds_before  # ... and closed after


def test_no_device_or_no_right_is_no_request_and_no_error(tmp_path: Path) -> None:
    with cpu_latency_held(device=tmp_path / "missing") as held:
        assert not held
    # Not writable, even for root (whom a file's mode would not stop): a directory.
    with cpu_latency_held(device=tmp_path) as held:
        assert not held


def test_disabled_touches_nothing(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"untouched")
    with cpu_latency_held(enabled=False, device=device) as held:
        assert not held
    assert device.read_bytes() == b"untouched"


@pytest.mark.skipif(
    not (DEVICE.exists() and os.access(DEVICE, os.R_OK | os.W_OK)),
    reason="needs write access to /dev/cpu_dma_latency (root on most systems)",
)
def test_the_kernel_polls_while_it_is_held_and_not_after(session_cpu_latency) -> None:
    with session_cpu_latency.released():  # the suite's own request (tests/conftest.py)
        before = _current()
        if before == 0:  # another process holds a 0 µs request: ours would change nothing
            pytest.skip("another process holds a 0 µs CPU latency request")
        with cpu_latency_held() as held:
            assert held
            assert _current() == 0
        assert _current() == before
