"""Dispatch from the kernel to a control law: built-in laws by number, user laws as functions.

Numba cannot cache a compiled function that receives another compiled function as an argument
(numba issue #6264: a new cache entry each session), so the built-in laws are called through an
integer ``law`` code, which keeps the kernel in the on-disk cache and makes a fresh ``hiform run``
start fast. The code's *type* selects the law at compile time (``int8``: LQR-I, ``int16``:
SMC-PD), so each built-in law gets a kernel of its own: a runtime branch between the two laws
inlined into one loop cost 140 ns a drone evaluation (2.3x the LQR-I law and the plant together).
A user law is passed as a function and compiled with the kernel in each session.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.extending import overload

from hiform.control.lqr_integral import lqr_integral_law
from hiform.control.smc_pd import smc_pd_law, smc_pd_thrust_gradient

__all__ = ["BUILTIN_LAWS", "LAW_CODES", "call_law", "call_thrust_gradient", "law_argument"]

BUILTIN_LAWS = (lqr_integral_law, smc_pd_law)
"""Built-in laws; the kernel's integer law code is the index in this tuple."""

LAW_CODES = (np.int8(0), np.int16(1))
"""The code of each built-in law, typed so that Numba compiles one kernel per law."""


def _is_code(law) -> bool:
    return isinstance(law, (int, np.integer))


def call_law(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    """Call the law ``law`` (a code of :data:`LAW_CODES` or a function) on one drone."""
    if _is_code(law):
        BUILTIN_LAWS[int(law)](t, x, c, sp, spdot, x0, cp, u, cdot, aux)
    else:
        law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)


_LAW_BY_BITWIDTH = {np.dtype(type(code)).itemsize * 8: law for code, law in zip(LAW_CODES, BUILTIN_LAWS)}


@overload(call_law, inline="always")
def _call_law_overload(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    if isinstance(law, types.Integer):
        builtin = _LAW_BY_BITWIDTH[law.bitwidth]

        def impl_builtin(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
            builtin(t, x, c, sp, spdot, x0, cp, u, cdot, aux)
        return impl_builtin

    def impl_fn(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
        law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)
    return impl_fn


def call_thrust_gradient(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
    """The stiff thrust gradient of ``law`` (see :func:`hiform.control.smc_pd.smc_pd_thrust_gradient`).

    Returns False, with nothing written, for laws that have none (LQR-I, user laws): the
    Rosenbrock-W integrator then runs explicitly for them.
    """
    if _is_code(law) and BUILTIN_LAWS[int(law)] is smc_pd_law:
        return smc_pd_thrust_gradient(t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd)
    return False


@overload(call_thrust_gradient, inline="always")
def _call_thrust_gradient_overload(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
    if isinstance(law, types.Integer) and _LAW_BY_BITWIDTH[law.bitwidth] is smc_pd_law:
        def impl_smc(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
            return smc_pd_thrust_gradient(t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd)
        return impl_smc

    def impl_none(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
        return False
    return impl_none


def law_argument(law):
    """What the kernel receives for ``law``: its built-in code, or the function itself."""
    for code, builtin in zip(LAW_CODES, BUILTIN_LAWS):
        if law is builtin:
            return code
    return law
