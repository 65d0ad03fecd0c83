# SPDX-License-Identifier: MIT
"""The error a user's own input causes: a path, a name or a number that cannot be used.

The command line prints a :class:`UserError` as one line ``error: <message>`` and exits with 2
(``-v`` shows the traceback). Its message names the file or value and what was expected. Library
code raises it (or one of the data errors that subclass ``ValueError``: ``ClipError``,
``AssetError``, ``SceneError``) for input it cannot use, never for a bug of its own.
"""

from __future__ import annotations


class UserError(ValueError):
    """Bad input from the user (a path, a name, a number); the message is shown as one line."""
