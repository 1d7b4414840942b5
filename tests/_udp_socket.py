"""What the kernel holds for a UDP socket of this host (Linux, ``/proc/net/udp``): the bytes that reached it
and its program has not read yet, and the datagrams that arrived while its receive buffer was full (dropped
before any read: a program stalled longer than its buffer lasts).

The reference controller reads what is still queued when it is stopped (SIGTERM) before its summary, so
its counts miss only the datagrams dropped on arrival.
"""

from __future__ import annotations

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


def dropped(port: int) -> int:
    """The datagrams the socket bound to ``port`` dropped on arrival (they never reached its program)."""
    return udp_socket(port)[1]
