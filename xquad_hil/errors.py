"""The one error type for things a user caused (a bad option, file, URL or
disk). `xquad-hil` prints its message as one line and exits 2; anything else
is a bug and keeps its traceback.
"""
from __future__ import annotations


class UserError(Exception):
    """A mistake or a condition the user can act on: the message is one line naming the
    file, option or URL. `exit_code` is 2, or 3 for a wait that timed out."""

    exit_code = 2


class UserTimeout(UserError):
    """A bounded wait ran out (nothing answered in time)."""

    exit_code = 3


class ConnectTimeout(UserTimeout):
    """No controller (or no bridge) answered within --connect-timeout."""
