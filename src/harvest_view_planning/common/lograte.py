"""Warnings logged once per reason, then counted: a user sees the cause, not a flood.

Nodes refuse bad input without stopping; the same fault usually repeats at the input's rate
(a planner sending stale commands at 10 Hz, a burst at 1 kHz). :class:`ReasonLog` decides what
to print: the first occurrence of each reason in full, then, while it keeps repeating, one line
per ``period_s`` saying how many more there were. The reason's key must not carry values that
change from one occurrence to the next (a step number, an age): those go in the text only.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import ConfigError

_VALUES = re.compile(r"\[[^\]]*\]|\([^)]*\)|(?<![A-Za-z])'[^']*'|\b(?:nan|inf)\b|[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?",
                     re.IGNORECASE)


def reason_key(text: str) -> str:
    """``text`` with its values (numbers, quoted names, bracketed lists) blanked out: one key
    for every occurrence of the same kind of fault."""
    return _VALUES.sub("#", text)


@dataclass
class _Seen:
    first_text: str
    last_report_s: float
    pending: int = 0  # occurrences since the last line
    total: int = 1


class ReasonLog:
    def __init__(self, period_s: float = 10.0):
        if not period_s > 0:
            raise ConfigError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = period_s
        self._seen: dict[object, _Seen] = {}

    def note(self, key: object, text: str, now_s: float) -> str | None:
        """Record one occurrence of reason ``key`` (described by ``text``) at ``now_s``; returns
        the line to log now, or None to stay quiet."""
        seen = self._seen.get(key)
        if seen is None:
            self._seen[key] = _Seen(text, now_s)
            return text
        seen.pending += 1
        seen.total += 1
        if now_s - seen.last_report_s >= self.period_s:
            line = (f"{text} (repeated {seen.pending} more time{'s' if seen.pending != 1 else ''} in the last "
                    f"{now_s - seen.last_report_s:.0f} s; {seen.total} in all)")
            seen.pending, seen.last_report_s = 0, now_s
            return line
        return None

    def count(self, key: object) -> int:
        """How many times ``key`` was noted."""
        seen = self._seen.get(key)
        return seen.total if seen else 0
