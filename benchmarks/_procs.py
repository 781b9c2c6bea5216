"""Process sampling shared by the benchmarks: CPU seconds and peak RSS from /proc."""

from __future__ import annotations

import os
from dataclasses import dataclass

CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass
class ProcSample:
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0


def sample(pid: int, into: ProcSample) -> None:
    """Update `into` with the process's CPU time and peak RSS (VmHWM), if it still runs."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/status") as fh:
            hwm = next((ln for ln in fh if ln.startswith("VmHWM:")), "VmHWM: 0 kB")
    except (FileNotFoundError, ProcessLookupError, StopIteration):
        return
    into.cpu_s = (int(fields[11]) + int(fields[12])) / CLK_TCK
    into.peak_rss_mb = max(into.peak_rss_mb, int(hwm.split()[1]) / 1024)
