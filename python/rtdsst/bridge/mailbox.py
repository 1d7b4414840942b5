"""A loop channel in shared memory: its writer's last messages, read at the reader's own instant.

On the pipelined schedule in real time no node waits on a message: each takes, at its
own deadline, the newest input its writer has published (:class:`rtdsst.nodes.runtime.HoldRule`).
A channel then needs no wake-up and no queue, only the last few messages where the
reader can see them. Over Zenoh each hop costs the two processes 60-70 us of CPU per
step on a 2-core VM (``bench/hop_cpu.py``), a quarter of a 4096 Hz period for each hop;
through this mailbox 2-22 us, and no system call.

Layout of the file ``/dev/shm/rtdsst-<run>-<channel>`` (little-endian):

``newest`` (u64)
    the step of the newest complete message + 1 (0: none yet).
``slots`` (``depth`` of them)
    each a sequence word (u64, odd while the writer writes the slot) followed by one
    message of the channel's layout; step ``k`` is in slot ``k % depth``.

The writer (the channel's one writer: the file, mode 0600, is made whole under a name of
its own and then linked in, which fails when the channel already has one)
makes a slot's word odd, writes the message, makes the word even, then publishes
``newest``. A reader copies a slot and keeps the copy only if the word was even and
unchanged around the copy (a sequence lock), and only if the message's own step is the
one it asked for (the writer may have wrapped round the ring meanwhile). CPython's
stores reach memory in program order on x86-64, the machines this is run on.
"""

from __future__ import annotations

import mmap
import os
import struct
from pathlib import Path

from rtdsst.bridge import wire

__all__ = ["MAILBOX_DEPTH", "Mailbox", "mailbox_path", "remove_mailboxes"]

#: Messages kept per channel: a follower that catches up after a stall of its core still
#: reads each step it missed, up to this many (125 ms at 2048 Hz).
MAILBOX_DEPTH = 256
_WORD = struct.Struct("<Q")
_HEAD = _WORD.size
_DIRECTORY = Path("/dev/shm")
_RETRIES = 8  # torn copies in a row before a read gives up (the writer rewrites the slot each step)


def mailbox_path(run_id: str, channel: str) -> Path:
    """The shared-memory file of ``channel`` in the run ``run_id``.

    Parameters
    ----------
    run_id : str
        The run's id (``zenoh.run_id`` once resolved).
    channel : str
        ``reference``, ``command`` or ``measurement``.

    Returns
    -------
    Path
        ``/dev/shm/rtdsst-<run>-<channel>``.
    """
    return _DIRECTORY / f"rtdsst-{run_id}-{channel}"


def remove_mailboxes(run_id: str, channels) -> None:
    """Remove the run's mailbox files: before its nodes start, and once they are gone (a killed writer leaves one).

    Parameters
    ----------
    run_id : str
        The run's id.
    channels : iterable of str
        The loop channels.
    """
    for channel in channels:
        mailbox_path(run_id, channel).unlink(missing_ok=True)


class Mailbox:
    """One channel's mailbox: :meth:`create` it as its writer, :meth:`attach` to it as a reader.

    Parameters
    ----------
    path : Path
        The shared-memory file.
    size : int
        The channel's message size [B] (its layout's).
    writer : bool
        True: create the file (it must not exist); False: open an existing one.
    depth : int
        Messages kept (:data:`MAILBOX_DEPTH`).
    """

    def __init__(self, path: Path, size: int, writer: bool, depth: int = MAILBOX_DEPTH):
        self.path, self.size, self.depth, self.writer = Path(path), int(size), int(depth), writer
        self.stride = _WORD.size + self.size
        total = _HEAD + self.depth * self.stride
        if writer:  # made whole under a name of its own, then linked in: a reader never sees it half made
            part = self.path.with_name(f"{self.path.name}.{os.getpid()}.part")
            fd = os.open(part, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
            try:
                os.ftruncate(fd, total)
                os.link(part, self.path)  # FileExistsError: the channel has a writer
            finally:
                part.unlink(missing_ok=True)
        else:
            fd = os.open(self.path, os.O_RDWR)
        try:
            if not writer and os.fstat(fd).st_size != total:
                raise ValueError(f"{self.path}: {os.fstat(fd).st_size} B, expected {total} B "
                                 f"({self.depth} messages of {self.size} B): another layout's mailbox")
            self._map = mmap.mmap(fd, total)
        finally:
            os.close(fd)
        self._view = memoryview(self._map)
        self._written = [0] * self.depth  # the writer's sequence word of each slot

    @classmethod
    def create(cls, path: Path, size: int, depth: int = MAILBOX_DEPTH) -> Mailbox:
        """The writer's mailbox, a new file (``FileExistsError`` when one is there: a second writer)."""
        return cls(path, size, True, depth)

    @classmethod
    def attach(cls, path: Path, size: int, depth: int = MAILBOX_DEPTH) -> Mailbox | None:
        """A reader's view of the writer's mailbox, or None while the writer has not created it."""
        try:
            return cls(path, size, False, depth)
        except FileNotFoundError:
            return None

    def write(self, step: int, data) -> None:
        """Publish message ``data`` (its layout's size) of step ``step`` (steps in order, one writer)."""
        view, slot = self._view, step % self.depth
        at = _HEAD + slot * self.stride
        word = self._written[slot] + 1
        _WORD.pack_into(view, at, word)  # odd: being written
        view[at + _WORD.size:at + self.stride] = data
        _WORD.pack_into(view, at, word + 1)
        self._written[slot] = word + 1
        _WORD.pack_into(view, 0, step + 1)

    def newest_step(self) -> int:
        """The step of the newest complete message (-1: none yet)."""
        return _WORD.unpack_from(self._view, 0)[0] - 1

    def read(self, max_step: int) -> bytes | None:
        """The message of the newest step <= ``max_step`` still kept, or None (none yet, or all newer).

        Never waits: a copy the writer tore is taken again, a few times at most.
        """
        view = self._view
        for _ in range(_RETRIES):
            step = min(self.newest_step(), max_step)
            if step < 0 or self.newest_step() - step >= self.depth:
                return None
            at = _HEAD + (step % self.depth) * self.stride
            before = _WORD.unpack_from(view, at)[0]
            data = bytes(view[at + _WORD.size:at + self.stride])
            if before % 2 == 0 and _WORD.unpack_from(view, at)[0] == before \
                    and wire.unpack_header(data).step == step:
                return data
        return None

    def close(self, unlink: bool | None = None) -> None:
        """Unmap; the writer also removes the file (``unlink``: override)."""
        self._view.release()
        self._map.close()
        if self.writer if unlink is None else unlink:
            self.path.unlink(missing_ok=True)
