"""Errors raised by hiform for invalid input.

Every error for bad input is a :class:`ValueError` subclass, so that callers can catch
``ValueError`` and the command line can turn it into one line on stderr with exit status 2.
A diverging simulation is *not* bad input: it is reported through
:attr:`hiform.result.SimResult.status` instead.
"""

from __future__ import annotations

__all__ = ["HiformError", "FormationError", "ConfigError", "HiformWarning"]


class HiformError(ValueError):
    """Base class of hiform's input errors; the message names the field and the value."""


class FormationError(HiformError):
    """A formation (file or object) is malformed or invalid (cycle, unknown leader, ...)."""


class ConfigError(HiformError):
    """An invalid setting: unknown controller or reference, non-positive step, bad case, ..."""


class HiformWarning(UserWarning):
    """A setting that runs but is probably not what was meant (e.g. an output step so coarse
    that the metrics come from a handful of samples); the command line prints it as one line."""
