"""Errors raised by hiform for invalid input.

Every error for bad input is a :class:`ValueError` subclass, so that callers can catch
``ValueError`` and the command line can turn it into one line on stderr with exit status 2.
A diverging simulation is *not* bad input: it is reported through
:attr:`hiform.result.SimResult.status` instead.
"""

from __future__ import annotations

__all__ = ["HiformError", "FormationError", "ConfigError", "HiformWarning", "shown", "finite_float"]


class HiformError(ValueError):
    """Base class of hiform's input errors; the message names the field and the value."""


class FormationError(HiformError):
    """A formation (file or object) is malformed or invalid (cycle, unknown leader, ...)."""


class ConfigError(HiformError):
    """An invalid setting: unknown controller or reference, non-positive step, bad case, ..."""


class HiformWarning(UserWarning):
    """A setting that runs but is probably not what was meant (e.g. an output step so coarse
    that the metrics come from a handful of samples); the command line prints it as one line."""


def shown(value, limit: int = 60) -> str:
    """``repr(value)`` for an error message, cut to ``limit`` characters (a 400-digit number in a
    file is echoed as its start and its length)."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text)} characters)"


def finite_float(value) -> float | None:
    """``float(value)`` if it is finite, else None (also for integers too large for a float)."""
    try:
        f = float(value)
    except (OverflowError, TypeError, ValueError):
        return None
    return f if f == f and f not in (float("inf"), float("-inf")) else None
