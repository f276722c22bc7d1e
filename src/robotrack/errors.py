"""User-facing errors.

Every problem caused by the user's input (a missing or corrupt file, a bad option, an
impossible config value) is raised as :class:`RobotrackError`; the CLI prints it as one line
and exits with status 2.
"""

from __future__ import annotations

import os

__all__ = ["RobotrackError"]


class RobotrackError(Exception):
    """An error in the user's input, reported as one line without a traceback.

    Parameters
    ----------
    message : str
        What is wrong, in words a user can act on.
    path : str or os.PathLike, optional
        The file the problem is in; it is put in front of the message.
    """

    def __init__(self, message: str, *, path: str | os.PathLike | None = None) -> None:
        self.message = message
        self.path = None if path is None else os.fspath(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)
