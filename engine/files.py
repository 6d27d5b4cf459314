"""Reading a file a user names (a BVH capture, a recipe): a regular file of bounded size, read
without ever waiting on a FIFO or reading a device that never ends. One way, for every reader."""

from __future__ import annotations

import os
import stat

from .errors import EngineError


class FileRefused(EngineError):
    """A file that is not read: ``reason`` says why in a few words (no path; the caller names it)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def file_kind(mode: int) -> str:
    """What a file of ``mode`` (``st_mode``) is, for a message: "a folder", "a FIFO", …"""
    for test, name in (
        (stat.S_ISREG, "a file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def read_regular(path: str | os.PathLike[str], limit: int, what: str) -> bytes:
    """The bytes of the regular file ``path`` of at most ``limit`` bytes, else ``FileRefused``
    ("a FIFO, not a regular file", "larger than the 1 MiB limit for a recipe"); ``what`` names
    the kind of file in that message. Opened non-blocking (a FIFO does not wait for a writer)
    and checked on the open descriptor (no race with a swapped file) before anything is read;
    read to the limit at most (a file that grows meanwhile, /dev/zero). Other failures to open
    or read are the ``OSError`` the kernel gives."""
    too_big = f"larger than the {limit / 2**20:g} MiB limit for {what}"
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # before fdopen, which refuses a folder on its own
            raise FileRefused(f"{file_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise FileRefused(too_big)
        f = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with f:
        raw = f.read(limit + 1)
    if len(raw) > limit:
        raise FileRefused(too_big)
    return raw
