"""The peak resident memory of the calling process itself.

``resource.getrusage(RUSAGE_SELF).ru_maxrss`` is not that on Linux: the kernel keeps
the high-water mark across ``execve``, so a worker started with the ``spawn`` method
(fork, then exec of a fresh interpreter) reports its *parent's* resident size at the
fork when that was larger (a pytest process near the end of the suite, 1 GB). The
``VmHWM`` line of ``/proc/self/status`` belongs to the address space, which exec
replaces, so it is the process's own.
"""

from __future__ import annotations

import resource
from pathlib import Path

_STATUS = Path("/proc/self/status")


def peak_rss_mb() -> float:
    """The process's own peak resident memory, MB (MiB); ``ru_maxrss`` where /proc is absent."""
    try:
        for line in _STATUS.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    # ru_maxrss: KiB on Linux, bytes on macOS; only reached off Linux
    usage = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return usage / 2**20 if usage > 2**32 else usage / 1024.0
