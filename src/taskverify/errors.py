"""Exceptions shared by every stage.

`InputError` is the one a user's mistake raises: a bad file, a bad value, a missing piece
of a workspace. Its message is always one line (see :func:`one_line`). The CLI turns it into
that line on stderr and exit code 2; anything else that escapes is an internal error (exit
code 1).
"""

from __future__ import annotations

import os


class TaskverifyError(Exception):
    """Base class of the errors taskverify raises on purpose."""


class InputError(TaskverifyError, ValueError):
    """Bad input from the user: names the file (or argument), the field and the problem.

    Parameters
    ----------
    path : str or os.PathLike or None
        The file, folder or argument the problem is in (``None`` for an in-memory value).
    problem : str
        What is wrong, in words a user can act on.
    field : str, optional
        The key, column or attribute inside ``path`` that is wrong, e.g. ``instances[2].split``.
    """

    def __init__(self, path: str | os.PathLike | None, problem: str, field: str | None = None):
        self.path = None if path is None else os.fspath(path)
        self.problem = problem
        self.field = field
        parts = [p for p in (self.path, field) if p]
        super().__init__(one_line(": ".join([*parts, problem])))

    def __reduce__(self):
        # rebuilt from its parts, so that it survives a worker process's pickling intact
        return (type(self), (self.path, self.problem, self.field))


MAX_MESSAGE = 1000  # characters of an error message; the rest is cut


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` as one printable line: control characters escaped (a key or value read
    from a user's file may hold a newline), and cut to ``limit`` characters."""
    out = "".join(
        ch if ch.isprintable() or ch == " " else ch.encode("unicode_escape").decode("ascii")
        for ch in text
    )
    return out if len(out) <= limit else out[: limit - 5] + " ..."


class SafetyError(TaskverifyError):
    """A robot command was refused because it would leave the safety limits."""
