"""Errors with a message a user can act on: what is wrong (file, key or value) and what to do."""

from __future__ import annotations


class NserError(Exception):
    """A user-facing error. Jobs print its message as one paragraph and exit with status 2."""


class ConfigError(NserError, ValueError):
    """A configuration value is invalid (names the key, the value and what is allowed)."""


class DataError(NserError):
    """A file or folder on disk is missing, damaged or of the wrong shape."""


def check_choice(key: str, value: object, allowed: list | tuple | set) -> None:
    """Raise ConfigError unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ConfigError(
            f"{key}={value!r} is not allowed; choose one of {sorted(map(str, allowed))}."
        )


def check_range(key: str, value: float, lo: float, hi: float) -> None:
    """Raise ConfigError unless lo <= value <= hi."""
    if not (lo <= float(value) <= hi):
        raise ConfigError(f"{key}={value!r} is out of range; it must lie in [{lo}, {hi}].")
