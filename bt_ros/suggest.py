"""Suggestions ("did you mean ...?") for every error that names something unknown.

One rule everywhere (it was written five times with two case rules): an exact
case-insensitive match wins, else the closest candidate by difflib's ratio (cutoff
0.6), compared case-insensitively and reported in the candidate's own spelling.
"""
from __future__ import annotations

import difflib
from typing import Any, Iterable


def closest(word: Any, candidates: Iterable[Any]) -> str | None:
    """The candidate closest to ``word``, or None when nothing is close."""
    names = sorted({str(c) for c in candidates})
    lowered: dict[str, str] = {}
    for name in names:
        lowered.setdefault(name.lower(), name)
    text = str(word).lower()
    if text in lowered and lowered[text] != str(word):
        return lowered[text]
    close = difflib.get_close_matches(text, [k for k in lowered if lowered[k] != str(word)], n=1, cutoff=0.6)
    return lowered[close[0]] if close else None


def did_you_mean(word: Any, candidates: Iterable[Any]) -> str:
    """`` (did you mean 'x'?)`` or the empty string, to append to a message."""
    best = closest(word, candidates)
    return f" (did you mean {best!r}?)" if best else ""
