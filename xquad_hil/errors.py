"""The project's own error types: what a user can cause gets one line, not a traceback."""


class UserError(Exception):
    """Something the user can fix; the message is one line naming what is wrong."""


class ConnectTimeout(UserError):
    """No controller answered within --connect-timeout (exit code 3)."""
