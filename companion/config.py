"""The one configuration reader of slungload: TOML files, shipped data files, typed fields.

Every TOML file the project reads (vehicle, gains, MPC weights, schedule,
scenario, the scenario's ``[plant]`` table) comes through :func:`load_toml` and
is validated through a :class:`Reader`, so every error reads alike::

    FILE: [section] field: message

(``FILE: field: message`` for a top-level key). Errors are ``ValueError``; the
commands turn them into one line on stderr and exit 2.

Shipped data files are found with :func:`data_path` (``companion/data/`` by
default; ``data_path("sim2.toml", "sim_bridge", "scenarios")`` for a built-in
scenario).

This is I/O and validation only; the dataclasses it fills are pure.
"""
from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

from companion.errors import SlungloadError

__all__ = ["load_toml", "load_file", "data_path", "FromToml", "Reader", "FieldError", "MISSING"]

Vec3 = tuple[float, float, float]


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: default meaning "the key is required"
MISSING: Any = _Missing()


class ConfigError(SlungloadError, ValueError):
    """A configuration file that cannot be read or holds a bad field: ``FILE: [section] field: message``."""


class FieldError(SlungloadError, ValueError):
    """A bad value of one named field, raised by a dataclass's own validation.

    ``str()`` is ``"Owner.field: message"``; :meth:`Reader.build` re-labels it as
    ``FILE: [section] field: message``.
    """

    def __init__(self, owner: str, field: str, message: str):
        super().__init__(f"{owner}.{field}: {message}")
        self.owner, self.field, self.message = owner, field, message


def load_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """Read a TOML file; errors are ``ConfigError`` (a ``ValueError``) starting with the path.

    Parameters
    ----------
    path : path of the file.
    what : what the file is, for the message ("vehicle file", "schedule file", ...).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: cannot read {what}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: cannot read {what}: is a directory") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror}") from None


def load_file(path: str | Path | None, default_name: str, what: str) -> tuple[dict[str, Any], str]:
    """``(data, source)`` of a TOML file, or of the shipped ``data_path(default_name)`` when ``path`` is None."""
    path = Path(path) if path is not None else data_path(default_name)
    return load_toml(path, what), str(path)


class FromToml:
    """Mixin of a parameter dataclass read from a TOML file: ``from_toml(path=None)``.

    The class names its shipped file (``DATA_FILE``, loaded for ``path=None``) and what it
    is (``FILE_KIND``, for messages) and provides ``from_dict(data, source=...)``.
    """

    DATA_FILE = ""
    FILE_KIND = "file"

    @classmethod
    def from_toml(cls, path: str | Path | None = None):
        """Load a file; ``None`` loads the shipped ``DATA_FILE``."""
        data, source = load_file(path, cls.DATA_FILE, cls.FILE_KIND)
        return cls.from_dict(data, source=source)


def data_path(name: str = "", package: str = "companion", folder: str = "data") -> Path:
    """Path of a shipped data file: ``PACKAGE/FOLDER/NAME`` (the folder itself for ``name=""``).

    ``data_path("pelican.toml")`` is the Table 3.1 vehicle, ``data_path("gains_table3_2.toml")``
    Table 3.2, ``data_path("mpc_weights.toml")`` eq. (4.24)'s weights,
    ``data_path("example_schedule.toml")`` the example schedule.
    """
    base = resources.files(package) / folder
    return Path(str(base / name)) if name else Path(str(base))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Reader:
    """Typed access to a TOML mapping; every error names file, section and field.

    Parameters
    ----------
    data : the parsed file (or any nested mapping).
    source : the file's name, first in every message.
    label : shown instead of the section name (e.g. ``"cable 2"`` for an array of tables).

    Every getter is ``get(section, key, default=MISSING)``; ``section=None`` is the
    top level. A missing key with no default is an error.
    """

    def __init__(self, data: Mapping[str, Any], source: str, label: str | None = None):
        self.data, self.source, self.label = data, source, label

    # -- locations and raw access ------------------------------------------------
    def where(self, section: str | None, key: str | None = None) -> str:
        """``FILE: [section] key`` (or ``FILE: key`` / ``FILE: [section]``)."""
        s = self.label or section
        parts = [f"{self.source}:"]
        if s:
            parts.append(f"[{s}]")
        if key:
            parts.append(key)
        return " ".join(parts)

    def error(self, section: str | None, key: str | None, message: str) -> ConfigError:
        """The project's error for a bad field: ``FILE: [section] key: message`` (``FILE: message`` for the
        file as a whole: no section, no key)."""
        if not (self.label or section or key):
            return ConfigError(f"{self.source}: {message}")
        return ConfigError(f"{self.where(section, key)}: {message}")

    def section(self, section: str | None, allowed: Iterable[str] | None = None) -> Mapping[str, Any]:
        """The table ``section`` (empty if absent); with ``allowed``, unknown keys are errors."""
        tbl = self.data if section is None else self.data.get(section, {})
        if not isinstance(tbl, Mapping):
            raise self.error(section, None, "must be a table")
        if allowed is not None:
            allowed = set(allowed)
            unknown = sorted(set(tbl) - allowed)
            if unknown:
                raise self.error(section, None, f"unknown key(s) {unknown}; known: {sorted(allowed)}")
        return tbl

    def has(self, section: str | None, key: str) -> bool:
        return key in self.section(section)

    def raw(self, section: str | None, key: str, default: Any = MISSING) -> Any:
        tbl = self.section(section)
        if key not in tbl:
            if default is MISSING:
                raise self.error(section, key, "missing")
            return default
        return tbl[key]

    # -- typed getters ---------------------------------------------------------------
    def number(self, section: str | None, key: str, default: Any = MISSING) -> float:
        v = self.raw(section, key, default)
        if v is None and default is None:
            return None  # type: ignore[return-value]
        if not _is_number(v):
            raise self.error(section, key, f"expected a finite number, got {v!r}")
        return float(v)

    def positive(self, section: str | None, key: str, default: Any = MISSING) -> float:
        v = self.number(section, key, default)
        if v is not None and v <= 0:
            raise self.error(section, key, f"must be > 0, got {v}")
        return v

    def nonnegative(self, section: str | None, key: str, default: Any = MISSING) -> float:
        v = self.number(section, key, default)
        if v is not None and v < 0:
            raise self.error(section, key, f"must be >= 0, got {v}")
        return v

    def integer(self, section: str | None, key: str, default: Any = MISSING, minimum: int | None = None) -> int:
        v = self.raw(section, key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(section, key, f"expected an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(section, key, f"must be an integer >= {minimum}, got {v!r}")
        return v

    def boolean(self, section: str | None, key: str, default: Any = MISSING) -> bool:
        v = self.raw(section, key, default)
        if not isinstance(v, bool):
            raise self.error(section, key, f"expected true or false, got {v!r}")
        return v

    def string(self, section: str | None, key: str, default: Any = MISSING) -> str:
        v = self.raw(section, key, default)
        if not isinstance(v, str):
            raise self.error(section, key, f"expected a string, got {v!r}")
        return v

    def choice(self, section: str | None, key: str, choices: Iterable[str], default: Any = MISSING) -> str:
        choices = tuple(choices)
        v = self.raw(section, key, default)
        if v not in choices:
            raise self.error(section, key, f"must be one of {choices}, got {v!r}")
        return v

    def vector(self, section: str | None, key: str, n: int, default: Any = MISSING,
               positive: bool = False, nonnegative: bool = False) -> tuple[float, ...]:
        v = self.raw(section, key, default)
        if not isinstance(v, (list, tuple)) or len(v) != n or not all(_is_number(c) for c in v):
            raise self.error(section, key, f"expected {n} finite numbers, got {v!r}")
        if positive and any(c <= 0 for c in v):
            raise self.error(section, key, "all components must be > 0")
        if nonnegative and any(c < 0 for c in v):
            raise self.error(section, key, f"expected {n} finite non-negative numbers, got {v!r}")
        return tuple(float(c) for c in v)

    def vec3(self, section: str | None, key: str, default: Any = MISSING,
             positive: bool = False, nonnegative: bool = False) -> Vec3:
        return self.vector(section, key, 3, default, positive=positive, nonnegative=nonnegative)  # type: ignore

    # -- building dataclasses ----------------------------------------------------------
    def build(self, section: str | None, cls: Any, locations: Mapping[str, tuple[str | None, str]] | None = None,
              **kwargs: Any) -> Any:
        """``cls(**kwargs)``; a :class:`FieldError` of its validation becomes ``FILE: [section] field: message``.

        ``locations`` maps a dataclass field to the ``(section, key)`` it was read from
        when that is not ``(section, field)``.
        """
        try:
            return cls(**kwargs)
        except FieldError as exc:
            sec, key = (locations or {}).get(exc.field, (section, exc.field))
            raise self.error(sec, key, exc.message) from None
        except (TypeError, ValueError) as exc:
            raise self.error(section, None, str(exc)) from None
