"""What every benchmark records about where and when it ran: the CPU, the load, the start time.

Figures taken on a shared machine mean little without the load they were taken under, so each
benchmark's JSON carries these beside its numbers.
"""

from __future__ import annotations

import math
import os
import platform
from datetime import datetime, timezone

__all__ = ["cpu_model", "load_average", "machine", "started_utc"]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what :mod:`platform` knows."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return model


def machine() -> str:
    """``"<cpu model>, <N> cores"``."""
    return f"{cpu_model()}, {os.cpu_count()} cores"


def load_average() -> tuple[float, float, float]:
    """The 1-, 5- and 15-minute load averages (NaN where the OS has none)."""
    if hasattr(os, "getloadavg"):
        one, five, fifteen = os.getloadavg()
        return (one, five, fifteen)
    return (math.nan, math.nan, math.nan)


def started_utc() -> str:
    """Now, UTC, to the second (ISO 8601)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")
