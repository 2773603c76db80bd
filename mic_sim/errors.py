"""Errors that are the user's to fix, for every part of mic-sim.

A command raises :class:`UserError` with a message that says what is wrong and what is expected
("motion.npy: needs at least 2 frames, got 1"); ``mic-sim`` (``mic_sim.cli.main``) prints it as one
line on stderr, ``mic-sim <command>: error: <message>``, and exits with status 2, without a
traceback. Anything else that escapes a command is a bug and keeps its traceback.

Library code may raise it too where a bad argument can only come from the user (a missing file, a
malformed scene); it is a ``ValueError``, so callers that catch those keep working.
"""

from __future__ import annotations

import os

# `mic-sim` exits with this status on a user error (as argparse does on a bad command line).
USAGE_STATUS = 2


class UserError(ValueError):
    """A mistake in what the user asked for: printed as one line, exit status 2, no traceback."""


def readable_file(path, what: str = "file") -> str:
    """``path`` as a string if it names a readable regular file, else a :class:`UserError` that says
    which of missing / a directory / unreadable it is."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise UserError(f"{p}: no such {what}")
    if os.path.isdir(p):
        raise UserError(f"{p}: is a directory, expected a {what}")
    if not os.access(p, os.R_OK):
        raise UserError(f"{p}: cannot be read (permission denied)")
    return p


def existing_dir(path, what: str = "folder") -> str:
    """``path`` as a string if it names an existing directory, else a :class:`UserError`."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise UserError(f"{p}: no such {what}")
    if not os.path.isdir(p):
        raise UserError(f"{p}: is a file, expected a {what}")
    return p
