"""What the kernel holds for a UDP socket of this host (Linux, ``/proc/net/udp``): the bytes that reached it
and its program has not read yet, and the datagrams that arrived while its receive buffer was full (dropped
before any read: a program stalled longer than its buffer lasts).

A program's own count of what it received is the truth only once it has read its queue: the reference
controller stopped (SIGTERM) with datagrams still queued never counts them.
"""

from __future__ import annotations

import time
from pathlib import Path

PROC_NET_UDP = Path("/proc/net/udp")


def udp_socket(port: int) -> tuple[int, int]:
    """(bytes waiting in the receive queue, datagrams dropped) of the IPv4 UDP socket bound to ``port``."""
    for line in PROC_NET_UDP.read_text().splitlines()[1:]:
        # sl local_address rem_address st tx_queue:rx_queue tr:tm->when retrnsmt uid timeout inode ref pointer drops
        fields = line.split()
        if int(fields[1].rsplit(":", 1)[1], 16) == port:
            return int(fields[4].split(":")[1], 16), int(fields[-1])
    raise LookupError(f"no UDP socket bound to port {port} in {PROC_NET_UDP}")


def read_out(port: int, timeout: float = 10.0) -> int:
    """Wait (up to ``timeout`` s) until the program bound to ``port`` has read everything queued at its
    socket; return the datagrams the socket dropped (they never reached the program)."""
    end = time.monotonic() + timeout
    queued, dropped = udp_socket(port)
    while queued and time.monotonic() < end:
        time.sleep(0.001)
        queued, dropped = udp_socket(port)
    return dropped
