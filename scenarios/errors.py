"""Errors of scenario files, located by file, line and key.

Every problem of a scenario file is reported as one line ``<file>:<line>: <key>: <problem>``
(``mine.toml:14: sweep.payload_kg: values must be non-negative numbers``), the key written by
:func:`energy_model.checks.format_location` like every other location of the project and the
line found by :mod:`scenarios.toml_lines`.
"""

from __future__ import annotations

from pathlib import Path

from energy_model.checks import format_location

from .toml_lines import key_lines, line_of

__all__ = ["ScenarioError", "ScenarioText"]


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file, line and key.

    Attributes
    ----------
    path : str or None
        The scenario file.
    line : int or None
        1-based line of the offending key, when known.
    key : str or None
        Dotted key path (``"sweep.payload_kg"``, ``"queries[1].origin"``).
    """

    def __init__(self, message: str, *, path=None, line=None, key=None):
        super().__init__(message)
        self.path = None if path is None else str(path)
        self.line = line
        self.key = key


class ScenarioText:
    """The text of one scenario file, to raise :class:`ScenarioError` at its keys.

    Parameters
    ----------
    path : pathlib.Path
        The scenario file (its name starts every message).
    text : str
        Its content (TOML, syntactically valid).
    """

    def __init__(self, path, text: str):
        self.path = Path(path)
        self.text = text
        self._lines: dict[tuple, int] | None = None

    @property
    def lines(self) -> dict[tuple, int]:
        """Key path -> line of the file (see :func:`scenarios.toml_lines.key_lines`)."""
        if self._lines is None:
            self._lines = key_lines(self.text)
        return self._lines

    def line(self, loc) -> int | None:
        """Line of the longest known prefix of a key path (None for the empty path)."""
        loc = tuple(loc)
        if not loc:
            return None
        return line_of(self.lines, loc)

    def error(self, loc, message: str, line_loc=None) -> ScenarioError:
        """A :class:`ScenarioError` at key path ``loc``.

        Parameters
        ----------
        loc : sequence of str or int
            Key path of the problem (empty: the file as a whole).
        message : str
            What is wrong.
        line_loc : sequence of str or int, optional
            Key path whose line is given, when it is not ``loc``'s.
        """
        loc = tuple(loc)
        line = self.line(line_loc or loc) if loc else None
        key = format_location(loc) if loc else None
        where = f"{self.path.name}:{line}" if line else f"{self.path.name}"
        text = f"{where}: {key}: {message}" if key else f"{where}: {message}"
        return ScenarioError(text, path=self.path, line=line, key=key)
