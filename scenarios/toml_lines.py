"""Line numbers of the keys of a TOML document, for error messages that point at a line.

:mod:`tomllib` parses a document but forgets where each key was written. :func:`key_lines`
scans the (syntactically valid) text once more, structurally, and maps every key path to the
line that defines it, so that a schema error found on the parsed document can be reported as
``farm.toml:39: sweep.payload_kg: ...``.

Key paths are tuples of keys and array indices, as in the parsed document: the second
``[[queries]]`` table is ``("queries", 1)``, the third element of an inline array is
``("sweep", "payload_kg", 2)``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence

__all__ = ["key_lines", "line_of", "locate_key"]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class _Scanner:
    """One pass over TOML text, recording the first line of every key path."""

    def __init__(self, text: str):
        self.s = text
        self.i = 0
        self.line = 1
        self.lines: dict[tuple, int] = {}
        self._aot_count: dict[tuple, int] = {}
        self._scan()

    # -- low-level ------------------------------------------------------------------------
    def _peek(self, k: int = 0) -> str:
        j = self.i + k
        return self.s[j] if j < len(self.s) else ""

    def _advance(self, k: int = 1) -> None:
        for _ in range(k):
            if self.i < len(self.s):
                if self.s[self.i] == "\n":
                    self.line += 1
                self.i += 1

    def _skip_ws(self, newlines: bool = False) -> None:
        while True:
            c = self._peek()
            if c in (" ", "\t", "\r") or (newlines and c == "\n"):
                self._advance()
            elif c == "#":
                while self._peek() not in ("\n", ""):
                    self._advance()
            else:
                return

    def _skip_string(self) -> str:
        q = self._peek()
        triple = self.s.startswith(q * 3, self.i)
        start = self.i
        if triple:
            self._advance(3)
            while self.i < len(self.s) and not self.s.startswith(q * 3, self.i):
                if q == '"' and self._peek() == "\\":
                    self._advance()
                self._advance()
            self._advance(3)
            while self._peek() == q:  # up to two extra quotes close a triple string
                self._advance()
        else:
            self._advance()
            while self._peek() not in (q, "\n", ""):
                if q == '"' and self._peek() == "\\":
                    self._advance()
                self._advance()
            self._advance()
        return self.s[start : self.i]

    def _key_part(self) -> str:
        c = self._peek()
        if c in ('"', "'"):
            raw = self._skip_string()
            if c == '"':
                try:
                    return json.loads(raw)
                except ValueError:
                    return raw[1:-1]
            return raw[1:-1]
        m = _BARE_KEY.match(self.s, self.i)
        if not m:
            self._advance()
            return ""
        self._advance(m.end() - self.i)
        return m.group(0)

    def _dotted_key(self) -> tuple:
        parts = []
        while True:
            self._skip_ws()
            parts.append(self._key_part())
            self._skip_ws()
            if self._peek() == ".":
                self._advance()
                continue
            return tuple(parts)

    def _resolve(self, keys: tuple) -> tuple:
        """Insert the current index after every array-of-tables prefix."""
        out: tuple = ()
        for k in keys:
            out = out + (k,)
            if out in self._aot_count:
                out = out + (self._aot_count[out] - 1,)
        return out

    def _record(self, path: tuple, line: int) -> None:
        self.lines.setdefault(path, line)

    # -- grammar ------------------------------------------------------------------------
    def _scan(self) -> None:
        table: tuple = ()
        while True:
            self._skip_ws(newlines=True)
            c = self._peek()
            if c == "":
                return
            line = self.line
            if c == "[":
                aot = self._peek(1) == "["
                self._advance(2 if aot else 1)
                keys = self._dotted_key()
                self._advance(2 if aot else 1)
                if aot:
                    parent = self._resolve(keys[:-1]) + (keys[-1],)
                    self._aot_count[parent] = self._aot_count.get(parent, 0) + 1
                    self._record(parent, line)
                    table = parent + (self._aot_count[parent] - 1,)
                else:
                    table = self._resolve(keys)
                self._record(table, line)
                continue
            keys = self._dotted_key()
            path = table + keys
            self._record(path, line)
            self._skip_ws()
            if self._peek() == "=":
                self._advance()
            self._value(path)

    def _value(self, path: tuple) -> None:
        self._skip_ws()
        c = self._peek()
        if c in ('"', "'"):
            self._skip_string()
        elif c == "[":
            self._advance()
            idx = 0
            while True:
                self._skip_ws(newlines=True)
                if self._peek() in ("]", ""):
                    self._advance()
                    return
                self._record(path + (idx,), self.line)
                self._value(path + (idx,))
                idx += 1
                self._skip_ws(newlines=True)
                if self._peek() == ",":
                    self._advance()
        elif c == "{":
            self._advance()
            while True:
                self._skip_ws()
                if self._peek() in ("}", ""):
                    self._advance()
                    return
                line = self.line
                keys = self._dotted_key()
                self._record(path + keys, line)
                self._skip_ws()
                if self._peek() == "=":
                    self._advance()
                self._value(path + keys)
                self._skip_ws()
                if self._peek() == ",":
                    self._advance()
        else:
            while self._peek() not in (",", "]", "}", "\n", "#", ""):
                self._advance()


def key_lines(text: str) -> dict[tuple, int]:
    """The line (1-based) of every key path of a TOML document.

    Parameters
    ----------
    text : str
        TOML document (syntactically valid; :mod:`tomllib` reports syntax errors itself).

    Returns
    -------
    dict of tuple to int
        Key path (keys and array indices) -> line where it is first defined: a table header,
        a ``key = value`` line, or the line of an element of an array or inline table.
    """
    return _Scanner(text).lines


def line_of(lines: Mapping[tuple, int], path: Sequence) -> int | None:
    """The line of the longest prefix of ``path`` found in ``lines`` (None: no prefix is).

    Parameters
    ----------
    lines : mapping of tuple to int
        What :func:`key_lines` returned.
    path : sequence of str or int
        Keys and array indices, e.g. ``("queries", 1, "origin")``.
    """
    path = tuple(path)
    for k in range(len(path), 0, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return None


def locate_key(text: str, path) -> int | None:
    """Line (1-based) where a key path is defined in TOML text.

    Parameters
    ----------
    text : str
        TOML document (syntactically valid).
    path : sequence of str or int, or str
        Keys and array indices, e.g. ``("queries", 1, "origin")``; a dotted string
        ``"sweep.payload_kg"`` is split on dots.

    Returns
    -------
    int or None
        The line of the longest prefix of ``path`` found in the text, None if none is.
    """
    if isinstance(path, str):
        path = tuple(path.split("."))
    return line_of(key_lines(text), path)
