"""The one place that decides how hiform's kernels are compiled.

All hot functions are decorated with :func:`njit`, which is :func:`numba.njit` with
``cache=True`` (compiled once per machine, then loaded from ``__pycache__``). With the environment
variable ``NUMBA_DISABLE_JIT=1`` Numba returns the plain Python functions, which tests use as
the reference for the compiled code.
"""

from __future__ import annotations

import warnings

import numba
from numba.core.errors import NumbaIRAssumptionWarning

__all__ = ["njit"]

# Numba's "internal pedantic check" (a variable of an inlined overload "is not in scope"), drawn
# when the sampled-data loop compiles: a note for Numba's developers, not for hiform's users.
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)


def njit(fn=None, **options):
    """``numba.njit(cache=True, **options)``; usable bare (``@njit``) or with options."""
    options.setdefault("cache", True)
    if fn is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(fn)
