"""Reading BVH motion-capture files (our own parser; no third-party BVH library; the writer is
``bvh_write.py``).

The reader keeps the file's channel values exactly (Euler angles in degrees, positions in the
file's units), with per-joint channel lists and rotation orders as written, so a clip can be
written back without loss (``bvh_write.py``: read → write → read is exact).

Layout of what we accept::

    HIERARCHY
    ROOT <name>
    {
        OFFSET <x> <y> <z>
        CHANNELS <n> <channel> ...       # any mix/order of X/Y/Z position and rotation
        JOINT <name> { ... }             # any number, nested
        End Site { OFFSET <x> <y> <z> }  # any number
    }
    MOTION
    Frames: <frames>
    Frame Time: <seconds>
    <one row of n_channels numbers per frame>

Keywords and channel names are matched case-insensitively, tokens may be separated by any
whitespace (tabs, CRLF), and a joint name is the rest of its line (so names may contain ``:``,
``.``, ``-`` and even single spaces, but no control characters). Anything else is refused with
a :class:`BvhError` that names the file and the line.

Bounds (module constants): a file is a regular file of at most 256 MiB (``MAX_FILE_BYTES``;
FIFOs, devices and directories are refused before they are read), with at most 1000 joints
(``MAX_JOINTS``) nested at most 256 deep (``MAX_DEPTH``; the hierarchy is parsed without
recursion), every channel value and OFFSET finite and within ±1e6 (``MAX_VALUE``: degrees, or
file units), and a Frame Time of 1e-4 to 10 seconds (``FRAME_TIME_RANGE``). The frame rows
must number exactly what ``Frames:`` says, and the hierarchy be at most 200 000 words
(``MAX_HIERARCHY_TOKENS``).
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from .errors import EngineError, control_char, printable
from .files import FileRefused, read_regular
from .motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion, Skeleton

__all__ = ["BvhError", "parse_bvh", "read_bvh"]

# Same grammar as NumPy's loadtxt float parser (ASCII digits only, no underscores or hex), so the
# slow per-line scan that locates an error agrees with the fast vectorised read.
_NUMBER = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|nan|inf|infinity)", re.IGNORECASE)
_INTEGER = re.compile(r"[0-9]+")
_FRAMES = re.compile(r"\s*frames\s*:\s*(\S*)\s*", re.IGNORECASE)
_FRAME_TIME = re.compile(r"\s*frame\s+time\s*:\s*(\S*)\s*", re.IGNORECASE)
_CHANNEL_NAMES = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_KEYWORDS = {"hierarchy", "root", "joint", "offset", "channels", "end", "site", "motion", "{", "}"}


# Bounds on what a file may hold. Every real capture is far inside them; past them a file is
# damaged or hostile, and its numbers would overflow the analogy's float64 sums (squared
# distances, cumulative costs) or allocate without end.
MAX_FILE_BYTES = 256 * 2**20  # a 256 MiB BVH is ~20 minutes of a 60-joint skeleton at 120 fps
MAX_JOINTS = 1000  # rigs with fingers and faces have a few hundred
MAX_DEPTH = 256  # joints nested in one chain; hand rigs are ~30 deep
MAX_VALUE = 1e6  # |channel value| and |OFFSET|: degrees (~2800 turns) or file units (10 km in cm)
FRAME_TIME_RANGE = (1e-4, 10.0)  # seconds per frame: 10 000 fps .. 0.1 fps
# The hierarchy of MAX_JOINTS joints, each with an End Site, is ~30 000 words on short lines.
MAX_HIERARCHY_TOKENS = 200_000
MAX_HIERARCHY_LINE = 100_000


class BvhError(EngineError):
    """A BVH file that cannot be read.

    The message is one line, ``"{path}:{line}: {what}"``, or ``"{path}: {what}"`` when no single
    line is to blame.

    Attributes
    ----------
    path : str
        The file (or ``"<string>"``) as given to the reader.
    line : int or None
        1-based line number of the problem.
    what : str
        The problem, without the location.
    """

    def __init__(self, path: str, line: int | None, what: str) -> None:
        self.path = str(path)
        self.line = line
        # Keep the message on one line whatever a token or the file's name contained.
        self.what = " ".join(what.split())
        shown = printable(self.path)
        where = shown if line is None else f"{shown}:{line}"
        super().__init__(f"{where}: {self.what}")

    def __reduce__(self) -> tuple[type[BvhError], tuple[str, int | None, str]]:
        # The default pickling would call BvhError(message); batch workers need it to survive.
        return type(self), (self.path, self.line, self.what)


def _show(token: str) -> str:
    """A token quoted for an error message, shortened so a binary blob cannot flood it."""
    return repr(token if len(token) <= 40 else token[:37] + "...")


class _Tokens:
    """The hierarchy part of a file as a token stream with line numbers.

    Tokenising stops at the first line that starts with ``MOTION``; that line's index is kept
    so the motion block can be read line-wise (and fast) afterwards. It also stops, setting
    ``cut_line``, past ``MAX_HIERARCHY_TOKENS`` tokens or at a line longer than
    ``MAX_HIERARCHY_LINE`` characters: a large file that is not BVH (or has no MOTION) must not
    become hundreds of millions of Python strings before the parser sees its first token.
    """

    def __init__(self, lines: list[str], path: str) -> None:
        self.path = path
        self.tokens: list[str] = []
        self.line_of: list[int] = []
        self.line_end: list[int] = []  # index one past the last token on the same line
        self.motion_index: int | None = None
        self.cut_line: int | None = None
        for i, text in enumerate(lines):
            if len(text) > MAX_HIERARCHY_LINE or len(self.tokens) > MAX_HIERARCHY_TOKENS:
                self.cut_line = i + 1
                break
            parts = text.split()
            if not parts:
                continue
            if parts[0].upper() == "MOTION":
                self.motion_index = i
                break
            end = len(self.tokens) + len(parts)
            self.tokens.extend(parts)
            self.line_of.extend([i + 1] * len(parts))
            self.line_end.extend([end] * len(parts))
        self.pos = 0

    @property
    def stop_line(self) -> int:
        """Line where the token stream ends: the MOTION line, else the last line with a token."""
        if self.motion_index is not None:
            return self.motion_index + 1
        return self.line_of[-1] if self.line_of else 1

    def error(self, line: int | None, what: str) -> BvhError:
        return BvhError(self.path, line, what)

    def peek(self) -> tuple[str | None, int]:
        if self.pos < len(self.tokens):
            return self.tokens[self.pos], self.line_of[self.pos]
        if self.cut_line is not None:  # not the end of the hierarchy: the end of what was read
            raise self.cut()
        return None, self.stop_line

    def next(self) -> tuple[str | None, int]:
        tok, line = self.peek()
        if tok is not None:
            self.pos += 1
        return tok, line

    def rest_of_line(self) -> list[str]:
        """Tokens after the last consumed one that are on the same line (not consumed)."""
        if self.pos == 0 or self.pos >= len(self.tokens):
            return []
        if self.line_of[self.pos] != self.line_of[self.pos - 1]:
            return []
        return self.tokens[self.pos : self.line_end[self.pos]]

    def cut(self) -> BvhError:
        return self.error(
            self.cut_line,
            f"hierarchy too long: more than {MAX_HIERARCHY_TOKENS} words, or a line longer than"
            f" {MAX_HIERARCHY_LINE} characters, before MOTION",
        )

    def ended(self, inside: str) -> BvhError:
        """The error for running out of hierarchy tokens while ``inside`` is still open."""
        if self.motion_index is not None:
            return self.error(self.stop_line, f"MOTION reached while {inside} is not closed (missing '}}')")
        return self.error(self.stop_line, f"unexpected end of file: {inside} is not closed (missing '}}')")

    def expect_open(self, inside: str) -> int:
        tok, line = self.next()
        if tok is None:
            raise self.ended(inside)
        if tok != "{":
            raise self.error(line, f"expected '{{' after {inside}, found {_show(tok)}")
        return line

    def numbers(self, count: int, what: str) -> list[float]:
        out = []
        for _ in range(count):
            tok, line = self.next()
            if tok is None:
                raise self.error(line, f"unexpected end of file in {what}")
            if not _NUMBER.fullmatch(tok):
                raise self.error(line, f"{what} needs {count} numbers, found {_show(tok)}")
            value = float(tok)
            if not np.isfinite(value):
                raise self.error(line, f"{what} has a non-finite value {_show(tok)}")
            if abs(value) > MAX_VALUE:
                raise self.error(line, f"{what} value {_show(tok)} is beyond ±{MAX_VALUE:g}")
            out.append(value)
        return out


class _HierarchyParser:
    """Recursive-descent parser for HIERARCHY ... (up to MOTION), filling Skeleton fields."""

    def __init__(self, tokens: _Tokens) -> None:
        self.tk = tokens
        self.names: list[str] = []
        self.name_lines: dict[str, int] = {}
        self.parents: list[int] = []
        self.offsets: list[list[float] | None] = []
        self.channels: list[tuple[str, ...] | None] = []
        self.end_parents: list[int] = []
        self.end_offsets: list[list[float]] = []
        self.root_line = 1

    def parse(self) -> Skeleton:
        tk = self.tk
        tok, line = tk.next()
        if tok is None or tok.upper() != "HIERARCHY":
            # Nothing of the file is quoted: it may be any file (a symlink to /etc/passwd, a
            # key), and the message goes to logs and reports.
            raise tk.error(line, "not a BVH file (no HIERARCHY header)")
        tok, line = tk.next()
        if tok is None:
            if tk.motion_index is None:
                raise tk.error(line, "no ROOT joint after HIERARCHY")
            raise tk.error(line, "no ROOT joint between HIERARCHY and MOTION")
        if tok.upper() != "ROOT":
            raise tk.error(line, f"expected ROOT after HIERARCHY, found {_show(tok)}")
        self.root_line = line
        self.joint(-1, "ROOT", line)
        tok, line = tk.peek()
        if tok is not None:
            if tok.upper() == "ROOT":
                raise tk.error(line, "several ROOT hierarchies are not supported")
            if tok == "}":
                raise tk.error(line, "unbalanced braces: '}' without a matching '{'")
            raise tk.error(line, f"unexpected {_show(tok)} after the ROOT hierarchy (expected MOTION)")
        return Skeleton(
            names=tuple(self.names),
            parents=np.array(self.parents, dtype=np.int64),
            offsets=np.array(self.offsets, dtype=np.float64).reshape(-1, 3),
            channels=tuple(c if c is not None else () for c in self.channels),
            end_parents=np.array(self.end_parents, dtype=np.int64),
            end_offsets=np.array(self.end_offsets, dtype=np.float64).reshape(-1, 3),
        )

    def open_joint(self, parent: int, keyword: str, keyword_line: int, depth: int) -> tuple[int, str, int]:
        """Read a joint's name and its '{'; returns (index, name, keyword line) for the stack."""
        tk = self.tk
        rest = tk.rest_of_line()
        name_tokens = rest[:-1] if rest and rest[-1] == "{" else rest
        if not name_tokens:
            raise tk.error(keyword_line, f"{keyword} without a joint name")
        name = " ".join(name_tokens)
        tk.pos += len(name_tokens)
        bad = control_char(name)
        if bad is not None:
            # Refused here, where it enters: the catalog's HDF5 strings cannot hold a NUL, and a
            # written B' or a report would carry the character on.
            raise tk.error(keyword_line, f"joint name {_show(name)} has a control character {bad!r}")
        if name in self.name_lines:
            raise tk.error(keyword_line, f"duplicate joint name {name!r} (first at line {self.name_lines[name]})")
        if len(self.names) >= MAX_JOINTS:
            raise tk.error(keyword_line, f"more than {MAX_JOINTS} joints (the limit for a skeleton)")
        if depth > MAX_DEPTH:
            raise tk.error(keyword_line, f"joints nested more than {MAX_DEPTH} deep (the limit for a skeleton)")
        self.name_lines[name] = keyword_line
        j = len(self.names)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append(None)
        self.channels.append(None)
        tk.expect_open(self.inside(name, keyword_line))
        return j, name, keyword_line

    @staticmethod
    def inside(name: str, keyword_line: int) -> str:
        return f"joint {name!r} (line {keyword_line})"

    def joint(self, parent: int, keyword: str, keyword_line: int) -> None:
        """The joint whose keyword was just read, with everything nested in it.

        Nested joints are kept on an explicit stack, not by recursion, so no nesting depth can
        exhaust Python's call stack (MAX_DEPTH bounds it instead, with a message).
        """
        tk = self.tk
        stack = [self.open_joint(parent, keyword, keyword_line, 0)]
        while stack:
            j, name, joint_line = stack[-1]
            tok, line = tk.next()
            if tok is None:
                raise tk.ended(self.inside(name, joint_line))
            up = tok.upper()
            if tok == "}":
                if self.offsets[j] is None:
                    raise tk.error(joint_line, f"joint {name!r} has no OFFSET")
                stack.pop()
            elif up == "OFFSET":
                if self.offsets[j] is not None:
                    raise tk.error(line, f"second OFFSET in joint {name!r}")
                self.offsets[j] = tk.numbers(3, "OFFSET")
            elif up == "CHANNELS":
                if self.channels[j] is not None:
                    raise tk.error(line, f"second CHANNELS in joint {name!r}")
                self.channels[j] = self.channel_list(line)
            elif up == "JOINT":
                stack.append(self.open_joint(j, "JOINT", line, len(stack)))
            elif up == "END":
                self.end_site(j, line)
            elif tok == "{":
                raise tk.error(line, f"unbalanced braces: unexpected '{{' in joint {name!r}")
            elif up == "ROOT":
                raise tk.error(line, f"ROOT inside joint {name!r}")
            else:
                raise tk.error(line, f"unknown keyword {_show(tok)} in joint {name!r}")

    def channel_list(self, line: int) -> tuple[str, ...]:
        tk = self.tk
        tok, tok_line = tk.next()
        if tok is None or not _INTEGER.fullmatch(tok):
            found = "nothing" if tok is None else _show(tok)
            raise tk.error(tok_line if tok is not None else line, f"CHANNELS needs a count, found {found}")
        count = int(tok)
        out: list[str] = []
        for _ in range(count):
            tok, tok_line = tk.next()
            name = None if tok is None else _CHANNEL_NAMES.get(tok.lower())
            if name is None:
                if tok is None or tok.lower() in _KEYWORDS or _NUMBER.fullmatch(tok):
                    raise tk.error(line, f"CHANNELS declares {count} channels but lists {len(out)}")
                raise tk.error(tok_line, f"unknown channel name {_show(tok)}")
            if name in out:
                raise tk.error(tok_line, f"channel {name} listed twice")
            out.append(name)
        tok, _ = tk.peek()
        if tok is not None and tok.lower() in _CHANNEL_NAMES:
            raise tk.error(line, f"CHANNELS declares {count} channels but lists more")
        return tuple(out)

    def end_site(self, parent: int, line: int) -> None:
        tk = self.tk
        tok, tok_line = tk.next()
        if tok is None or tok.upper() != "SITE":
            found = "nothing" if tok is None else _show(tok)
            raise tk.error(tok_line, f"expected 'Site' after 'End', found {found}")
        # Some exporters name their End Sites ("End Site Head_end"); the name is not kept.
        rest = tk.rest_of_line()
        if rest and rest[0] != "{":
            tk.pos += len(rest) - (rest[-1] == "{")
        inside = f"End Site (line {line})"
        tk.expect_open(inside)
        offset = None
        while True:
            tok, tok_line = tk.next()
            if tok is None:
                raise tk.ended(inside)
            if tok == "}":
                break
            if tok.upper() == "OFFSET":
                if offset is not None:
                    raise tk.error(tok_line, "second OFFSET in End Site")
                offset = tk.numbers(3, "OFFSET")
            elif tok == "{":
                raise tk.error(tok_line, "unbalanced braces: unexpected '{' in End Site")
            else:
                raise tk.error(tok_line, f"unknown keyword {_show(tok)} in End Site")
        if offset is None:
            raise tk.error(line, "End Site has no OFFSET")
        self.end_parents.append(parent)
        self.end_offsets.append(offset)


def _next_content_line(lines: list[str], start: int) -> int:
    """Index of the first non-blank line at or after ``start`` (len(lines) if none)."""
    i = start
    while i < len(lines) and not lines[i].strip():
        i += 1
    return i


def _locate_bad_row(path: str, rows: list[str], first_line: int, n_channels: int) -> None:
    """Raise a BvhError for the first frame row that is not n_channels finite numbers, if any."""
    row = 0
    for k, text in enumerate(rows):
        parts = text.split()
        if not parts:
            continue
        row += 1
        line = first_line + k
        if len(parts) != n_channels:
            raise BvhError(
                path, line, f"frame row {row} has {len(parts)} values, expected {n_channels} (one per channel)"
            )
        for tok in parts:
            if not _NUMBER.fullmatch(tok):
                raise BvhError(path, line, f"frame row {row}: {_show(tok)} is not a number")
            if not np.isfinite(float(tok)):
                raise BvhError(path, line, f"frame row {row}: non-finite value {_show(tok)}")
            if abs(float(tok)) > MAX_VALUE:
                raise BvhError(path, line, f"frame row {row}: value {_show(tok)} is beyond ±{MAX_VALUE:g}")


def parse_bvh(text: str, path: str = "<string>") -> Motion:
    """Parse the text of a BVH file.

    Parameters
    ----------
    text : str
        Whole file contents; LF, CRLF or CR line endings.
    path : str
        Where the text came from, for error messages; its base name becomes ``Motion.name``.

    Returns
    -------
    Motion
        ``channels`` is (frames, n_channels) in file column order: degrees and file units.

    Raises
    ------
    BvhError
        With the file and line of the first problem found.
    """
    path = str(path)
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text.strip():
        raise BvhError(path, None, "empty file")
    if "\n" not in text and "\r" in text:
        text = text.replace("\r", "\n")  # classic Mac line endings
    # CR of CRLF stays on each line; str.split() treats it as whitespace, so nothing else cares.
    lines = text.split("\n")

    tokens = _Tokens(lines, path)
    parser = _HierarchyParser(tokens)
    skeleton = parser.parse()
    if tokens.motion_index is None:
        if tokens.cut_line is not None:
            raise tokens.cut()
        raise BvhError(path, tokens.stop_line, "missing MOTION section after the hierarchy")
    motion_line = tokens.motion_index + 1
    if len(lines[tokens.motion_index].split()) != 1:
        raise BvhError(path, motion_line, "unexpected text after MOTION")
    if skeleton.n_channels == 0:
        raise BvhError(path, parser.root_line, "no joint has any CHANNELS")

    i = _next_content_line(lines, tokens.motion_index + 1)
    m = _FRAMES.fullmatch(lines[i]) if i < len(lines) else None
    if m is None:
        raise BvhError(path, min(i + 1, len(lines)), "expected 'Frames: <count>' after MOTION")
    if not _INTEGER.fullmatch(m.group(1)):
        raise BvhError(path, i + 1, f"Frames: needs a whole number, found {_show(m.group(1))}")
    n_frames = int(m.group(1))
    frames_line = i + 1

    i = _next_content_line(lines, i + 1)
    m = _FRAME_TIME.fullmatch(lines[i]) if i < len(lines) else None
    if m is None:
        raise BvhError(path, min(i + 1, len(lines)), "expected 'Frame Time: <seconds>' after Frames:")
    if not _NUMBER.fullmatch(m.group(1)):
        raise BvhError(path, i + 1, f"Frame Time: needs a number, found {_show(m.group(1))}")
    frame_time = float(m.group(1))
    lo, hi = FRAME_TIME_RANGE
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(path, i + 1, f"Frame Time must be a positive number of seconds, found {_show(m.group(1))}")
    if not lo <= frame_time <= hi:
        raise BvhError(
            path, i + 1, f"Frame Time {_show(m.group(1))} is outside {lo:g}..{hi:g} s ({1 / hi:g} to {1 / lo:g} fps)"
        )

    rows = lines[i + 1 :]
    first_row_line = i + 2
    n_ch = skeleton.n_channels
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # loadtxt's "input contained no data"
            # One C-level pass parses every number and checks every row has the same width.
            data = np.loadtxt(rows, dtype=np.float64, comments=None, ndmin=2)
    except ValueError as exc:
        _locate_bad_row(path, rows, first_row_line, n_ch)
        raise BvhError(path, None, f"unreadable frame data ({exc})") from exc
    if data.size == 0:
        data = np.zeros((0, n_ch))
    if data.shape[1] != n_ch:
        _locate_bad_row(path, rows, first_row_line, n_ch)
        raise BvhError(path, None, f"frame rows have {data.shape[1]} values, expected {n_ch}")
    if data.shape[0] != n_frames:
        raise BvhError(path, frames_line, f"Frames: says {n_frames} but the file has {data.shape[0]} frame rows")
    if not (np.abs(data) <= MAX_VALUE).all():  # also false for NaN
        _locate_bad_row(path, rows, first_row_line, n_ch)
        raise BvhError(path, None, f"non-finite value, or one beyond ±{MAX_VALUE:g}, in the frame data")
    return Motion(skeleton, data, frame_time, os.path.basename(path))


def read_bvh(path: str | os.PathLike[str]) -> Motion:
    """Read a BVH file.

    Parameters
    ----------
    path : str or PathLike
        The file. Text is UTF-8 (with or without BOM); other bytes are read as Latin-1.

    Returns
    -------
    Motion
        ``name`` is the file's base name (e.g. ``"131_02.bvh"``).

    Raises
    ------
    BvhError
        When the file is not a BVH file we can read (message names file and line): also when
        it is not a regular file (a FIFO, a device, a directory, after following symlinks) or
        is larger than ``MAX_FILE_BYTES``, or its base name (the clip's name) has a control
        character.
    OSError
        When the file cannot be opened.
    """
    try:
        raw = read_regular(path, MAX_FILE_BYTES, "a BVH file")
    except FileRefused as e:
        raise BvhError(str(path), None, e.reason) from None
    bad = control_char(os.path.basename(os.fsdecode(path)))
    if bad is not None:
        # The base name becomes the clip's name, printed in tables and written in B' files.
        raise BvhError(str(path), None, f"file name has a control character {bad!r} (rename the file)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        # Latin-1 maps every byte, so a binary file still gets a "not a BVH file" message.
        text = raw.decode("latin-1")
    return parse_bvh(text, str(path))
