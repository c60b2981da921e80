"""Reading one tree file from disk without trusting the path.

Anyone on the DDS domain can set the executor's ``tree_file``, and a tree file can
``include`` any path, so a read must not block (a FIFO nobody writes), never end
(``/dev/zero``), exhaust memory (a huge file) or read kernel files that report no
size (``/proc``, ``/sys``). Only regular files are read, and at most ``MAX_BYTES``.
"""
from __future__ import annotations

import os
import stat

from bt_ros.yaml_source import MAX_BYTES, Mark

_REFUSED_TREES = ("/proc", "/sys")  # kernel files: report size 0, may block or change


class ReadProblem(Exception):
    """The file cannot be read as a tree file. ``mark`` is a position inside it, or
    None when the problem belongs at the place that named the file."""

    def __init__(self, message: str, mark: Mark | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark


def path_problem(path: str) -> str | None:
    """Why a path as written cannot be a file name (NUL and other control characters)."""
    for ch in path:
        if ord(ch) < 32 or ord(ch) == 127:
            return f"the path contains the control character U+{ord(ch):04X}"
    return None


def is_inside(path: str, directory: str) -> bool:
    """Whether the (already realpath'd) ``path`` is ``directory`` or below it."""
    try:
        return os.path.commonpath([path, directory]) == directory
    except ValueError:  # different drives, or relative and absolute mixed
        return False


def read_text(path: str) -> str:
    """The UTF-8 text of a regular file of at most MAX_BYTES; ReadProblem otherwise."""
    problem = path_problem(path)
    if problem:
        raise ReadProblem(problem)
    real = os.path.realpath(path)
    if any(is_inside(real, top) for top in _REFUSED_TREES):
        raise ReadProblem(f"{path} is a system file ({real}); only regular tree files are read")
    try:
        st = os.stat(real)
    except FileNotFoundError:
        raise ReadProblem(f"file not found: {path}") from None
    except OSError as exc:
        raise ReadProblem(f"cannot read {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ReadProblem(f"cannot read {path}: {_what(st.st_mode)}, not a regular file")
    try:  # O_NONBLOCK: a file swapped for a FIFO after the stat must not block the open
        fd = os.open(real, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ReadProblem(f"file not found: {path}") from None
    except OSError as exc:
        raise ReadProblem(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ReadProblem(f"cannot read {path}: {_what(st.st_mode)}, not a regular file")
        if st.st_size > MAX_BYTES:
            raise ReadProblem(f"{path} is larger than {MAX_BYTES // (1024 * 1024)} MiB")
        chunks: list[bytes] = []
        size = 0
        while size <= MAX_BYTES:
            chunk = os.read(fd, MAX_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise ReadProblem(f"cannot read {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > MAX_BYTES:  # it grew after the fstat
        raise ReadProblem(f"{path} is larger than {MAX_BYTES // (1024 * 1024)} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[:exc.start]
        line = before.count(b"\n") + 1
        column = len(before[before.rfind(b"\n") + 1:].decode("utf-8", "replace")) + 1
        raise ReadProblem("the file is not UTF-8 text (an invalid byte here)", Mark(line, column)) from None


def _what(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a special file"
