"""Strict readers of JSON documents: each check names the file and the key, and nothing is guessed."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Mapping

from ..errors import MillIdentError

_SHA256 = re.compile(r"[0-9a-f]{64}")


def read_json(path: Path, error: type[MillIdentError]) -> Any:
    """The JSON value of ``path``; ``error`` naming the file when it cannot be read or parsed."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text ({exc})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None


class Checker:
    """Checks on one document: ``source`` (the file) and ``error`` (the exception class) name every failure."""

    def __init__(self, source: str, error: type[MillIdentError]) -> None:
        self.source = source
        self.error = error

    def fail(self, key: str, what: str) -> MillIdentError:
        """The error for ``key``: ``<file>: '<key>' <what>``."""
        return self.error(f"{self.source}: '{key}' {what}")

    def document(self, data: Any, schema: str, keys: tuple[str, ...], required: tuple[str, ...]) -> Mapping[str, Any]:
        """The top level of a document: an object with ``schema``, only ``keys``, all of ``required``."""
        if not isinstance(data, Mapping):
            raise self.error(f"{self.source}: expected a JSON object at the top level")
        found = self.required(data, "schema")
        if found != schema:
            raise self.fail("schema", f"is {found!r}, expected {schema!r}")
        self.keys(data, keys, "")
        for key in required:
            self.required(data, key)
        return data

    def mapping(self, data: Mapping[str, Any], key: str, where: str = "") -> Mapping[str, Any]:
        """``data[key]``, which must be present and an object."""
        value = self.required(data, key, where)
        if not isinstance(value, Mapping):
            raise self.fail(_path(where, key), f"must be an object, got {type(value).__name__}")
        return value

    def sequence(self, data: Mapping[str, Any], key: str, where: str = "") -> list[Any]:
        """``data[key]``, which must be present and a list."""
        value = self.required(data, key, where)
        if not isinstance(value, list):
            raise self.fail(_path(where, key), f"must be a list, got {type(value).__name__}")
        return value

    def required(self, data: Mapping[str, Any], key: str, where: str = "") -> Any:
        """``data[key]``; missing is an error naming it."""
        if key not in data:
            raise self.fail(_path(where, key), "is missing")
        return data[key]

    def text(self, data: Mapping[str, Any], key: str, where: str = "") -> str:
        """``data[key]``, which must be a string."""
        value = self.required(data, key, where)
        if not isinstance(value, str):
            raise self.fail(_path(where, key), f"must be a string, got {value!r}")
        return value

    def integer(self, data: Mapping[str, Any], key: str, where: str = "") -> int:
        """``data[key]``, which must be an integer (not a boolean)."""
        value = self.required(data, key, where)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(_path(where, key), f"must be an integer, got {value!r}")
        return value

    def flag(self, data: Mapping[str, Any], key: str, where: str = "") -> bool:
        """``data[key]``, which must be true or false."""
        value = self.required(data, key, where)
        if not isinstance(value, bool):
            raise self.fail(_path(where, key), f"must be true or false, got {value!r}")
        return value

    def number_or_null(self, value: Any, key: str) -> float | None:
        """``value`` as a float, or None for JSON null; anything else is an error naming ``key``."""
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(key, f"must be a finite number or null, got {value!r}")
        return float(value)

    def keys(self, data: Mapping[str, Any], allowed: tuple[str, ...] | frozenset[str], where: str) -> None:
        """Every key of ``data`` is one of ``allowed``; an unknown one is an error naming it."""
        unknown = [k for k in data if k not in allowed]
        if unknown:
            raise self.fail(_path(where, str(unknown[0])), f"is not a known key; expected one of "
                                                        f"{', '.join(sorted(allowed))}")

    def hashes(self, data: Mapping[str, Any], key: str, where: str = "") -> dict[str, str]:
        """``data[key]``: an object of file name -> lower-case hex sha256."""
        block = self.mapping(data, key, where)
        out = {}
        for name, digest in block.items():
            if not isinstance(digest, str) or not _SHA256.fullmatch(digest):
                raise self.fail(_path(_path(where, key), str(name)), f"must be a hex sha256, got {digest!r}")
            out[str(name)] = digest
        return out


def _path(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
