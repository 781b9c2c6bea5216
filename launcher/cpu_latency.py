"""A CPU wake-up latency request held while a local run lasts (Linux PM QoS).

A lockstep tick is a relay of short bursts between six processes on a few cores: each waits
a fraction of a millisecond for the next message. A core with nothing to run enters an idle
state, and waking from it costs time and, in a virtual machine whose guest halts its vCPU
when idle, cold caches: on this project's 2-core VM a Zenoh put after 2 ms idle cost 80 µs
against 12.5 µs back to back, and paper-fig16 ran at 15.5-16.5x real time. Writing 0 to
`/dev/cpu_dma_latency` asks the kernel for idle states that wake within 0 µs, i.e. to poll
instead of halting; the request lasts while the file stays open and ends when it is closed
or the process dies, so nothing outlives the run. With it the same mission ran at 25.7-26.4x
(docs/decisions.md, "A CPU latency request while a local run lasts").

The cost is that idle cores spin for the length of the run. `swarm up --no-cpu-latency` does
without. The device is root's (mode 0600) on most systems: elsewhere the request is skipped
and the run goes on as before.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
from collections.abc import Iterator
from pathlib import Path

log = logging.getLogger("swarm.cpu_latency")

DEVICE = Path("/dev/cpu_dma_latency")
LATENCY_US = 0  # [µs] the wake-up latency asked for: poll, never halt


@contextlib.contextmanager
def cpu_latency_held(
    enabled: bool = True, latency_us: int = LATENCY_US, device: Path = DEVICE
) -> Iterator[bool]:
    """Hold a `latency_us` PM QoS request on `device` for the block; yields whether it is held
    (False when disabled, or the device is missing or not writable: nothing else changes)."""
    fd = None
    if enabled:
        try:
            fd = os.open(device, os.O_WRONLY)
            os.write(fd, struct.pack("i", int(latency_us)))
        except OSError as err:
            if fd is not None:
                os.close(fd)
                fd = None
            log.info("no CPU latency request (%s: %s)", device, err.strerror or err)
    try:
        yield fd is not None
    finally:
        if fd is not None:
            os.close(fd)


def idle_cpus(held: bool) -> str:
    """What idle CPUs do, for a benchmark's header line."""
    return "poll (a 0 µs CPU latency request, as swarm up holds)" if held else "may sleep"
