# SPDX-License-Identifier: MIT
"""The error a user's own input causes: a path, a name or a number that cannot be used.

The command line prints a :class:`UserError` as one line ``error: <message>`` and exits with 2
(``-v`` shows the traceback). Its message names the file or value and what was expected. Library
code raises it (or one of the data errors that subclass ``ValueError``: ``ClipError``,
``AssetError``, ``SceneError``) for input it cannot use, never for a bug of its own.
"""

from __future__ import annotations

import re


class UserError(ValueError):
    """Bad input from the user (a path, a name, a number); the message is shown as one line."""


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def one_line(e: BaseException | str, limit: int = 400) -> str:
    """A library's error text (torch's, e.g.) as one line for a message: ANSI colour codes removed, its lines joined
    with "; " (torch puts the reason on the second line), and when longer than ``limit`` characters cut after the last
    whole line or sentence that fits, never mid-word, with "..." marking the cut. Empty text: the exception's type."""
    text = _ANSI.sub("", str(e))
    parts = [ln.strip().rstrip(":;").strip() for ln in text.splitlines() if ln.strip()]
    if not parts:
        return type(e).__name__ if isinstance(e, BaseException) else ""
    joined = "; ".join(parts)
    if len(joined) <= limit:
        return joined
    head = joined[:limit]
    cut = max(head.rfind("; "), head.rfind(". "))
    if cut < limit // 4:  # no clause boundary early enough: the last whole word
        cut = head.rfind(" ")
    return (head[:cut] if cut > 0 else head).rstrip(" ;,.") + " ..."
