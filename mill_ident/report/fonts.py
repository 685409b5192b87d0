"""Fonts of the report's PDF and figures: DejaVu, and Noto CJK where it is installed.

matplotlib draws each character with the first font of the family list that has it
(font fallback). The list is DejaVu Sans (or DejaVu Sans Mono), then Noto Sans CJK when the
Debian package ``fonts-noto-cjk`` is installed (README, .ci/run), so Chinese, Japanese and
Korean names print and can be searched and copied. A character that no font of the list has
(an emoji, say) is written as ``[U+1F600]`` by `renderable`, so no glyph is a blank box and
matplotlib prints no "Glyph missing" warning.
"""

from __future__ import annotations

import functools
import glob

from ..display import neutralise_bidi

#: Where Debian's fonts-noto-cjk puts the sans faces (regular first).
CJK_FONT_GLOBS = ("/usr/share/fonts/opentype/noto/NotoSansCJK-Regular.ttc",
                  "/usr/share/fonts/opentype/noto/NotoSansCJK-Bold.ttc",
                  "/usr/share/fonts/**/NotoSansCJK*-Regular.ttc", "/usr/share/fonts/**/NotoSansCJK*-Bold.ttc")
SANS = "DejaVu Sans"
MONO = "DejaVu Sans Mono"


@functools.lru_cache(maxsize=1)
def cjk_family() -> str | None:
    """The family name of the installed Noto Sans CJK ("Noto Sans CJK JP"), registered with
    matplotlib; None when the fonts are not installed."""
    from matplotlib import font_manager

    files: list[str] = []
    for pattern in CJK_FONT_GLOBS:
        files += [f for f in sorted(glob.glob(pattern, recursive=True)) if f not in files]
    family = None
    for path in files:
        try:
            font_manager.fontManager.addfont(path)
            if family is None:
                family = font_manager.FontProperties(fname=path).get_name()
        except (OSError, RuntimeError, ValueError):
            continue
    return family


def families(kind: str = "sans-serif") -> list[str]:
    """The fallback list for ``kind`` "sans-serif" or "monospace"."""
    first = [MONO, SANS] if kind == "monospace" else [SANS]
    cjk = cjk_family()
    return first + ([cjk] if cjk else [])


@functools.lru_cache(maxsize=1)
def covered() -> frozenset[int]:
    """Every code point some font of the fallback lists has a glyph for."""
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font

    points: set[int] = set()
    paths = {font_manager.findfont(font_manager.FontProperties(family=name), fallback_to_default=False)
             for name in families("monospace") + families("sans-serif")}
    for path in paths:
        try:
            points.update(FT2Font(path).get_charmap())
        except (OSError, RuntimeError):
            continue
    return frozenset(points)


def renderable(text: str) -> str:
    """``text`` with bidi controls neutralised and every character no font has as ``[U+XXXX]``
    (tabs, newlines and spaces kept)."""
    text = neutralise_bidi(str(text))
    if text.isascii():
        return text
    have = covered()
    return "".join(c if ord(c) in have or c in "\n\t " else f"[U+{ord(c):04X}]" for c in text)


def rc() -> dict[str, object]:
    """matplotlib settings of the report: the fallback lists for sans-serif and monospace text."""
    return {"font.family": families("sans-serif"), "font.sans-serif": families("sans-serif"),
            "font.monospace": families("monospace")}
