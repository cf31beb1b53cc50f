"""The one place that decides how hiform's kernels are compiled.

All hot functions are decorated with :func:`njit`, which is :func:`numba.njit` with
``cache=True`` (compiled once per machine, then loaded from ``__pycache__``); ``internal=True``
marks those that only compiled code calls. With the environment
variable ``NUMBA_DISABLE_JIT=1`` Numba returns the plain Python functions, which tests use as
the reference for the compiled code.
"""

from __future__ import annotations

import warnings

import numba
from numba.core.errors import NumbaIRAssumptionWarning

__all__ = ["njit", "numba_options"]

# Numba's "internal pedantic check" (a variable of an inlined overload "is not in scope"), drawn
# when the sampled-data loop compiles: a note for Numba's developers, not for hiform's users.
warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning)


def numba_options(internal: bool = False, **options) -> dict:
    """The :func:`numba.njit` options that :func:`njit` passes, the disk cache aside."""
    if internal:
        options.update(no_cpython_wrapper=True, no_cfunc_wrapper=True)
    return options


def njit(fn=None, **options):
    """``numba.njit(cache=True, **options)``; usable bare (``@njit``) or with options.

    ``internal=True`` is for a kernel called from compiled code only: it gets no Python entry
    point (nor C one), whose wrapper Numba otherwise generates and optimises on every first
    compile (for ROS34PW2's step, unpacking its nested bundles, about 0.4 s of IR alone). Such a
    function cannot be called from Python.
    """
    options = numba_options(**options)
    options.setdefault("cache", True)
    if fn is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(fn)
