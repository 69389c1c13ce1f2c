"""Subcommands of ``evplan``.

Each module here defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``,
and keeps its heavy imports inside ``run`` so that ``evplan --help`` stays fast.
"""

from __future__ import annotations

import os

__all__ = ["file_problem"]


def file_problem(path: str | os.PathLike, what: str = "file") -> str:
    """Why ``path``, which is not a file, cannot be read as one: ``"<what> not found"``, or
    ``"is a directory, not a <what>"`` for a directory (so that an error does not call a
    directory missing).

    Parameters
    ----------
    path : str or path-like
        The path given for a file that is not one.
    what : str
        What the file is, as the message names it (``"file"``, ``"query file"``).
    """
    if os.path.isdir(path):
        return f"is a directory, not a {what}"
    return f"{what} not found"
