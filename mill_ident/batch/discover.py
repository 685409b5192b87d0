"""Which campaigns a batch runs: the campaign folders under a folder, or those a manifest lists.

A batch manifest is a TOML file (any name ending in ``.toml`` other than ``campaign.toml``)::

    # campaigns of the X axis, one per measurement session
    campaigns = [
        "2026-11-03",            # path relative to this file
        "../other/2026-12-01",
    ]

Each campaign's results go to ``OUT/<its folder name>/``, so the folder names must differ.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..campaign.manifest import MANIFEST_NAME
from ..errors import MillIdentError


@dataclass(frozen=True)
class CampaignSource:
    """One campaign of a batch: its output name (the folder name) and its folder."""

    name: str
    path: Path


def discover_campaigns(root: str | Path) -> tuple[CampaignSource, ...]:
    """The campaigns of ``root`` in name order; raises MillIdentError when ``root`` is unusable.

    ``root`` is a folder whose sub-folders holding a ``campaign.toml`` are the campaigns
    (others, and hidden ones, are ignored), or a batch manifest (module docstring). A
    campaign listed in a manifest but missing is kept: it fails on its own in the batch.
    """
    root = Path(root)
    if not root.exists():
        raise MillIdentError(f"{root}: no such folder or batch manifest")
    if root.is_dir():
        sources = _from_folder(root)
    elif root.suffix == ".toml" and root.name != MANIFEST_NAME:
        sources = _from_manifest(root)
    else:
        raise MillIdentError(f"{root}: expected a folder of campaign folders or a batch manifest "
                             f"(a .toml file with campaigns = [...])")
    seen: dict[str, Path] = {}
    for source in sources:
        if source.name in seen:
            raise MillIdentError(f"{root}: two campaigns share the folder name {source.name!r} "
                                 f"({seen[source.name]} and {source.path}); results go to OUT/<folder name>")
        seen[source.name] = source.path
    return tuple(sorted(sources, key=lambda s: s.name))


def _from_folder(root: Path) -> list[CampaignSource]:
    if (root / MANIFEST_NAME).is_file():
        raise MillIdentError(f"{root}: is itself a campaign folder; a batch takes the folder that holds "
                             f"campaign folders (or a batch manifest)")
    sources = [CampaignSource(p.name, p.resolve()) for p in sorted(root.iterdir())
               if p.is_dir() and not p.name.startswith(".") and (p / MANIFEST_NAME).is_file()]
    if not sources:
        raise MillIdentError(f"{root}: no campaign folders here (sub-folders with a {MANIFEST_NAME})")
    return sources


def _from_manifest(path: Path) -> list[CampaignSource]:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise MillIdentError(f"{path}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise MillIdentError(f"{path}: not UTF-8 text ({exc})") from None
    unknown = sorted(set(document) - {"campaigns"})
    if unknown:
        raise MillIdentError(f"{path}: unknown key(s) {', '.join(map(repr, unknown))}; a batch manifest "
                             f"has only campaigns = [...]")
    entries = document.get("campaigns")
    if not isinstance(entries, list) or not entries:
        raise MillIdentError(f"{path}: needs campaigns = [\"folder\", ...], a non-empty list of paths "
                             f"relative to this file")
    sources = []
    for index, entry in enumerate(entries, start=1):
        if not isinstance(entry, str) or not entry.strip():
            raise MillIdentError(f"{path}: campaigns entry {index} must be a non-empty path string, got {entry!r}")
        folder = (path.parent / entry).resolve()
        if folder.is_file() and folder.name == MANIFEST_NAME:
            folder = folder.parent
        if not folder.name:
            raise MillIdentError(f"{path}: campaigns entry {index} ({entry!r}) has no folder name")
        sources.append(CampaignSource(folder.name, folder))
    return sources
