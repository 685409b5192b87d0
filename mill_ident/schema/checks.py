"""Strict readers of JSON documents: each check names the file and the key, and nothing is guessed."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Mapping

from ..errors import MillIdentError

_SHA256 = re.compile(r"[0-9a-f]{64}")


#: Largest size of a JSON document mill-ident reads, bytes (a params.json is tens of KB).
MAX_JSON_BYTES = 64 * 1024 ** 2


def read_utf8_text(path: Path, error: type[MillIdentError]) -> str:
    """The text of ``path`` decoded as UTF-8; ``error`` naming the file when it cannot be read or
    is not UTF-8 (the byte and its offset). Shared by `read_json` and the fit config reader
    (`mill_ident.identify._settings.read_config_file`)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
                    f"({exc.reason})") from None


def read_json(path: Path, error: type[MillIdentError]) -> Any:
    """The JSON value of ``path``; ``error`` naming the file when it cannot be read or parsed.

    Refused with the file named: unreadable, not UTF-8 (the byte and its offset), larger
    than `MAX_JSON_BYTES`, not JSON, nested deeper than `mill_ident.limits.MAX_JSON_DEPTH`,
    an integer of more digits than Python converts.
    """
    from ..limits import MAX_JSON_DEPTH

    try:
        size = path.stat().st_size
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if size > MAX_JSON_BYTES:
        raise error(f"{path}: {size} bytes, larger than the {MAX_JSON_BYTES} a JSON document of mill-ident may be")
    text = read_utf8_text(path, error)
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise error(f"{path}: not usable JSON: nested deeper than {MAX_JSON_DEPTH} levels") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise error(f"{path}: not usable JSON: {' '.join(str(exc).split())}") from None
    depth = json_depth(value)
    if depth > MAX_JSON_DEPTH:
        raise error(f"{path}: not usable JSON: nested {depth} levels deep, more than {MAX_JSON_DEPTH}")
    return value


def read_result_json(path: str | Path, file_name: str, *, command: str,
                     error: type[MillIdentError]) -> tuple[Path, Any]:
    """(the file, its JSON value) of a result folder's ``file_name`` (``path`` a folder) or of the
    file ``path`` itself; ``error`` naming the folder when it holds no such file (run
    'mill-ident ``command``' first) and, through `read_json`, the file when it is unusable.
    Shared by `mill_ident.schema.read_fit` and `mill_ident.schema.read_contour`."""
    p = Path(path)
    if p.is_dir():
        p = p / file_name
        if not p.is_file():
            raise error(f"{p.parent}: no {file_name} here (run 'mill-ident {command}' first)")
    return p, read_json(p, error)


def json_depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (a scalar is 0, ``[]`` is 1), without recursion."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in children)
    return deepest


#: Largest magnitude of any model parameter in a parameter file (model.md units: V, mm, s):
#: far beyond any feed axis, far inside float64, so products and squares do not overflow.
MAX_PARAM_MAGNITUDE = 1e9
#: Largest motor constant K, mm/(s^2 V) (the thesis axis: ~340).
MAX_MOTOR_K = 1e8
#: Largest ripple period P, mm.
MAX_RIPPLE_PERIOD_MM = 1e6


def model_value_problems(data: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Range problems of the model part of a parameter file, as (key, what is wrong); empty when none.

    Checked before anything is built from the values (issue 15: K = 1e308, a harmonic order of
    10^7 or 10^400): every number of motor, ripple and friction at most `MAX_PARAM_MAGNITUDE` in
    magnitude, K <= `MAX_MOTOR_K`, period <= `MAX_RIPPLE_PERIOD_MM`, at most
    `mill_ident.limits.MAX_HARMONICS` harmonics with distinct orders 1..`MAX_HARMONIC_ORDER`.
    Types and missing keys are `mill_ident.model.params.Params.from_dict`'s to report.
    """
    from ..limits import MAX_HARMONIC_ORDER, MAX_HARMONICS

    out: list[tuple[str, str]] = []

    def number(key: str, value: Any, limit: float = MAX_PARAM_MAGNITUDE) -> None:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                magnitude = abs(float(value))
            except OverflowError:
                magnitude = math.inf
            if not magnitude <= limit and (math.isfinite(magnitude) or isinstance(value, int)):
                out.append((key, f"= {value:.6g} is beyond the sensible magnitude {limit:g}"
                            if math.isfinite(magnitude) else f"is an integer beyond any sensible magnitude"))

    for section in ("motor", "friction"):
        block = data.get(section)
        if isinstance(block, Mapping):
            for key, value in block.items():
                number(f"{section}.{key}", value, MAX_MOTOR_K if (section, key) == ("motor", "K")
                       else MAX_PARAM_MAGNITUDE)
    ripple = data.get("ripple")
    if isinstance(ripple, Mapping):
        number("ripple.period", ripple.get("period"), MAX_RIPPLE_PERIOD_MM)
        harmonics = ripple.get("harmonics")
        if isinstance(harmonics, list):
            if len(harmonics) > MAX_HARMONICS:
                out.append(("ripple.harmonics", f"lists {len(harmonics)} harmonics, more than {MAX_HARMONICS}"))
                return out
            seen: dict[int, int] = {}
            for i, h in enumerate(harmonics):
                if not isinstance(h, Mapping):
                    continue
                order = h.get("order")
                where = f"ripple.harmonics[{i}]"
                if isinstance(order, int) and not isinstance(order, bool):
                    if order > MAX_HARMONIC_ORDER:
                        shown = f"{order}" if order < 10 ** 30 else f"an integer of {len(str(order))} digits"
                        out.append((f"{where}.order", f"is {shown}, beyond the highest order "
                                                      f"{MAX_HARMONIC_ORDER} (mill_ident.limits.MAX_HARMONIC_ORDER)"))
                    elif order in seen:
                        out.append((f"{where}.order", f"{order} repeats ripple.harmonics[{seen[order]}]"))
                    seen.setdefault(order, i)
                for key in ("a", "b", "phase"):
                    number(f"{where}.{key}", h.get(key))
    return out


def check_model_values(data: Any, source: str, error: type[MillIdentError]) -> None:
    """Raise ``error`` naming ``source`` and the key at the first of `model_value_problems`."""
    if isinstance(data, Mapping):
        problems = model_value_problems(data)
        if problems:
            key, what = problems[0]
            raise error(f"{source}: '{key}' {what}")


def physical_problems(params: Any) -> list[tuple[str, str]]:
    """Signs a replayable model must have, as (key, what is wrong): K > 0, c_v >= 0, a0 >= 0
    (Coulomb), a2 >= 0 (viscous), sigma0 > 0, sigma1 >= 0 (model.md); without a friction section
    also the rigid model's f_c >= 0, which a replay then simulates. With one, the replay uses the
    LuGre map, and a negative f_c is the fit's own flag (`identify.sanity`), not a reason to
    refuse the model: the rigid stage gives one on an axis whose friction varies along the
    stroke (issue 22), and validate's adequacy tests are what should say so.
    ``params``: a `mill_ident.model.params.Params`."""
    out: list[tuple[str, str]] = []
    checks = []
    motor = getattr(params, "motor", None)
    friction = getattr(params, "friction", None)
    if motor is not None:
        checks += [("motor.K", motor.K, False), ("motor.c_v", motor.c_v, True)]
        if friction is None:
            checks.append(("motor.f_c", motor.f_c, True))
    if friction is not None:
        checks += [("friction.a0", friction.a0, True), ("friction.a2", friction.a2, True),
                   ("friction.sigma0", friction.sigma0, False), ("friction.sigma1", friction.sigma1, True)]
    for key, value, zero_ok in checks:
        if value is None:
            continue
        if not (value >= 0 if zero_ok else value > 0):
            out.append((key, f"must be {'>=' if zero_ok else '>'} 0 for a physical model, got {value:g}"))
    return out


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

    def integer(self, data: Mapping[str, Any], key: str, where: str = "", *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        """``data[key]``, which must be an integer (not a boolean) within [minimum, maximum]."""
        value = self.required(data, key, where)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(_path(where, key), f"must be an integer, got {_short(value)}")
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            low = "" if minimum is None else f">= {minimum}"
            high = "" if maximum is None else f"<= {maximum}"
            raise self.fail(_path(where, key), f"must be an integer {' and '.join(x for x in (low, high) if x)}, "
                                               f"got {_short(value)}")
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


def _short(value: Any) -> str:
    """``repr(value)``, cut to 60 characters (a 400-digit integer stays one readable line)."""
    text = repr(value) if not isinstance(value, int) or abs(value) < 10 ** 30 else f"an integer of {len(str(abs(value)))} digits"
    return text if len(text) <= 60 else text[:57] + "..."


def _path(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
