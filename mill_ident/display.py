"""Untrusted text (campaign names, run labels, file names, messages) made safe to show.

Names come from campaign.toml and params.json, so they may hold anything: bidirectional
control characters that reverse the text after them on screen (U+202A-202E, U+2066-2069,
U+200E, U+200F, U+061C), or megabytes. Every place that shows a name (HTML and PDF report,
CLI tables, batch summary) shows `neutralise_bidi` of it, and titles show `display_name`:
at most `TITLE_CHARS` characters. The whole name stays in params.json (its provenance).
"""

from __future__ import annotations

#: The bidirectional control characters (Unicode 15: embeddings, overrides, isolates, marks).
BIDI_CONTROLS = ("\u202a", "\u202b", "\u202c", "\u202d", "\u202e", "\u2066", "\u2067", "\u2068", "\u2069",
                 "\u200e", "\u200f", "\u061c")
_BIDI_TABLE = {ord(c): f"[U+{ord(c):04X}]" for c in BIDI_CONTROLS}

#: Characters of a name in a title, heading or table cell (then "…").
TITLE_CHARS = 80
ELLIPSIS = "\u2026"


def neutralise_bidi(text: str) -> str:
    """``text`` with every bidi control character shown as ``[U+202E]`` instead of obeyed."""
    return text.translate(_BIDI_TABLE)


def shorten(text: str, limit: int = TITLE_CHARS) -> str:
    """``text`` when at most ``limit`` characters, else its first ``limit - 1`` and "…"."""
    return text if len(text) <= limit else text[: max(0, limit - 1)] + ELLIPSIS


def display_name(text: str, limit: int = TITLE_CHARS) -> str:
    """A name as titles show it: shortened to ``limit`` characters, bidi controls neutralised."""
    return neutralise_bidi(shorten(str(text), limit))
