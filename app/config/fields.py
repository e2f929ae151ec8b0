"""Typed reads from a parsed TOML table that name the offending key on error."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from app.config.errors import ConfigError, InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_MISSING = object()


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax errors into a `ConfigError` naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError("", "file not found", str(path)) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"not valid TOML: {e}", str(path)) from None
    except OSError as e:
        raise ConfigError("", f"cannot read: {e}", str(path)) from None


class Table:
    """A view on one TOML table that remembers its dotted path, so every error says which key is wrong.

    Call `finish()` once all keys are read: any key that was not read is reported as unknown (a typo in a
    scenario must not be silently ignored).
    """

    def __init__(self, data: dict[str, Any], path: str = "", source: str | None = None):
        if not isinstance(data, dict):
            raise ConfigError(path, f"expected a table, got {type(data).__name__}", source)
        self.data = data
        self.path = path
        self.source = source
        self._read: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, message: str) -> ConfigError:
        return ConfigError(self.key(name), message, self.source)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = _MISSING) -> Any:
        self._read.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise self.error(name, "required key is missing")
            return default
        return self.data[name]

    def str(self, name: str, default: Any = _MISSING, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"{value!r} is not one of {', '.join(choices)}")
        return value

    def bool(self, name: str, default: Any = _MISSING) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {value!r}")
        return value

    def int(self, name: str, default: Any = _MISSING, minimum: int | None = None) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be >= {minimum}, got {value}")
        return value

    def float(
        self,
        name: str,
        default: Any = _MISSING,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self.raw(name, default)
        return check_float(self.key(name), value, minimum, maximum, positive, self.source)

    def vector(self, name: str, n: int | None = None, default: Any = _MISSING) -> np.ndarray:
        value = self.raw(name, default)
        return check_vector(self.key(name), value, n, self.source)

    def table(self, name: str, default: Any = _MISSING) -> Table:
        value = self.raw(name, default)
        return Table(value, self.key(name), self.source)

    def tables(self, name: str) -> list[Table]:
        """An array of tables (``[[name]]``); absent means empty."""
        value = self.raw(name, [])
        if not isinstance(value, list):
            raise self.error(name, "expected an array of tables")
        return [Table(item, f"{self.key(name)}[{i}]", self.source) for i, item in enumerate(value)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            raise self.error(unknown[0], "unknown key" + (f" (also: {', '.join(unknown[1:])})" if unknown[1:] else ""))


def check_float(
    key: str,
    value: Any,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    source: str | None = None,
    error: type[InputError] = ConfigError,
) -> float:
    """Validate one finite number; used for TOML values (`ConfigError`) and for values that come from a UI at run
    time (`error=Refusal`)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(key, f"expected a number, got {value!r}", source)
    value = float(value)
    if not math.isfinite(value):
        raise error(key, f"must be finite, got {value}", source)
    if positive and value <= 0.0:
        raise error(key, f"must be > 0, got {value}", source)
    if minimum is not None and value < minimum:
        raise error(key, f"must be >= {minimum}, got {value}", source)
    if maximum is not None and value > maximum:
        raise error(key, f"must be <= {maximum}, got {value}", source)
    return value


def check_vector(key: str, value: Any, n: int | None = None, source: str | None = None) -> np.ndarray:
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise ConfigError(key, f"expected an array of numbers, got {value!r}", source)
    out = np.array([check_float(f"{key}[{i}]", x, source=source) for i, x in enumerate(value)], dtype=float)
    if n is not None and out.shape != (n,):
        raise ConfigError(key, f"expected {n} numbers, got {len(out)}", source)
    return out
