"""Dispatch from the kernel to a control law: built-in laws by a typed code, user laws by a keyed type.

Numba cannot cache a compiled function that receives another compiled function as an argument
(numba issue #6264: a new cache entry each session), so the built-in laws are called through an
integer ``law`` code, which keeps the kernel in the on-disk cache and makes a fresh ``hiform run``
start fast. The code's *type* selects the law at compile time (``int8``: LQR-I, ``int16``:
SMC-PD), so each built-in law gets a kernel of its own: a runtime branch between the two laws
inlined into one loop cost 140 ns a drone evaluation (2.3x the LQR-I law and the plant together).

Each built-in law is inlined where the kernel calls it (its hot loops). Cold paths (set-up, the
RK4 redo of the stiff integrator's mode-change steps, the last sample) call it through
:func:`outlined`, whose unsigned code (``uint8``, ``uint16``) selects a copy compiled once, not
inlined: a smaller kernel, compiled sooner, with the same arithmetic.

A user law compiled with Numba is handed over as a :class:`UserLaw`: an object whose Numba type
is named by a key (module, qualified name, and a digest of the source files the law and the Numba
functions it calls are in, and of its closure), not by the function object. The kernel
specialised on that type is cacheable like the built-in ones, so a second process loads the
compiled code instead of compiling it again. A law whose key cannot be made (no source file, a
closure that cannot be pickled) is passed as the function itself, compiled in each session.

The key sees edits to the files the law and the Numba functions it calls are defined in. As with
Numba's own ``cache=True``, it does not see a module-level value changed at run time, nor an
edit to plain-Python code the law does not call directly; delete the ``__pycache__`` entries of
:mod:`hiform.engine` (or set ``NUMBA_CACHE_DIR``) after such a change.

The dispatch is two inline overloads, :func:`call_law` and :func:`call_thrust_gradient`, made
with :func:`hiform._jit.inline_overload`: typed once per argument types and never compiled on
their own (Numba did both afresh, each time with the whole law).
"""

from __future__ import annotations

import hashlib
import inspect
import pickle
import sys

import numba
import numpy as np
from numba import types
from numba.extending import NativeValue, models, register_model, typeof_impl, unbox

from hiform._jit import inline_overload
from hiform.control.lqr_integral import lqr_integral_law
from hiform.control.smc_pd import smc_pd_law, smc_pd_thrust_gradient

__all__ = ["BUILTIN_LAWS", "LAW_CODES", "OUTLINED_CODES", "UserLaw", "call_law", "call_thrust_gradient",
           "is_cacheable", "law_argument", "outlined", "user_law_key"]

BUILTIN_LAWS = (lqr_integral_law, smc_pd_law)
"""Built-in laws; the kernel's integer law code is the index in this tuple."""

LAW_CODES = (np.int8(0), np.int16(1))
"""The code of each built-in law, typed so that Numba compiles one kernel per law."""

OUTLINED_CODES = (np.uint8(0), np.uint16(1))
"""The codes of the same laws called out of line (:func:`outlined`)."""


def _not_inlined(fn):
    """A copy of the Numba function ``fn`` that its callers call instead of inlining (the
    callers are cached; the copy itself is compiled only when one of them is)."""
    return numba.njit(inline="never")(fn.py_func) if hasattr(fn, "py_func") else fn


_OUTLINED_LAWS = tuple(_not_inlined(f) for f in BUILTIN_LAWS)
_OUTLINED_THRUST_GRADIENT = _not_inlined(smc_pd_thrust_gradient)


class UserLawType(types.Type):
    """The Numba type of a :class:`UserLaw`: equal for equal keys, in any process."""

    def __init__(self, law_key: str):
        self.law_key = law_key
        super().__init__(name=f"UserLaw({law_key})")


register_model(UserLawType)(models.OpaqueModel)


@unbox(UserLawType)
def _unbox_user_law(typ, obj, c):
    return NativeValue(c.context.get_dummy_value())


_USER_LAWS: dict[str, object] = {}
"""The Numba function behind each key made in this process (read when a kernel is compiled)."""


class UserLaw:
    """A user's Numba-compiled law as the cached kernel takes it (see the module docstring).

    Calling it calls the law. Made by :func:`law_argument`; ``key`` is :func:`user_law_key`'s.
    """

    __slots__ = ("key", "dispatcher")

    def __init__(self, dispatcher, key: str):
        self.key, self.dispatcher = key, dispatcher
        _USER_LAWS[key] = dispatcher

    def __call__(self, *args):
        return self.dispatcher(*args)

    def __repr__(self) -> str:
        return f"UserLaw({self.key})"


@typeof_impl.register(UserLaw)
def _typeof_user_law(val, c):
    return UserLawType(val.key)


def _called_dispatchers(py_func, seen: set) -> None:
    """Add to ``seen`` the Numba functions that ``py_func`` names as globals, recursively."""
    codes = [py_func.__code__]
    while codes:
        code = codes.pop()
        codes.extend(k for k in code.co_consts if inspect.iscode(k))
        for name in code.co_names:
            value = py_func.__globals__.get(name)
            if hasattr(value, "py_func") and value not in seen:
                seen.add(value)
                _called_dispatchers(value.py_func, seen)


def user_law_key(dispatcher) -> str | None:
    """The cache key of a Numba-compiled law: ``module:qualname:digest``, the digest taken over
    the source files of the law and of the Numba functions it calls, and its closure's values;
    None when one of them cannot be read, or when the law's module is not in ``sys.modules``
    (then the law is compiled in each session)."""
    py_func = getattr(dispatcher, "py_func", None)
    module = sys.modules.get(getattr(py_func, "__module__", None))
    if module is None or getattr(module, "__dict__", None) is not py_func.__globals__:
        return None  # a cached kernel finds its law's module again by name: it must be importable
    digest = hashlib.sha256()
    try:
        if py_func.__closure__:
            digest.update(pickle.dumps(tuple(c.cell_contents for c in py_func.__closure__)))
        funcs = {dispatcher}
        _called_dispatchers(py_func, funcs)
        files = sorted({inspect.getsourcefile(f.py_func) or "" for f in funcs})
        if "" in files:
            return None
        for path in files:
            with open(path, "rb") as fh:
                digest.update(path.encode() + b"\0" + fh.read())
    except Exception:  # no source, an unpicklable closure: not cacheable, not an error
        return None
    return f"{py_func.__module__}:{py_func.__qualname__}:{digest.hexdigest()[:20]}"


_USER_LAW_ARGS: dict[object, object] = {}


def _is_code(law) -> bool:
    return isinstance(law, (int, np.integer))


def call_law(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    """Call the law ``law`` (a code of :data:`LAW_CODES` or a function) on one drone."""
    if _is_code(law):
        BUILTIN_LAWS[int(law)](t, x, c, sp, spdot, x0, cp, u, cdot, aux)
    else:
        law(t, x, c, sp, spdot, x0, cp, u, cdot, aux)


_LAW_BY_BITWIDTH = {np.dtype(type(code)).itemsize * 8: law for code, law in zip(LAW_CODES, BUILTIN_LAWS)}
_OUTLINED_BY_BITWIDTH = {np.dtype(type(code)).itemsize * 8: law
                         for code, law in zip(OUTLINED_CODES, _OUTLINED_LAWS)}


def _builtin(law_type):
    """The built-in law (inlined or out of line) that the integer type ``law_type`` selects."""
    table = _LAW_BY_BITWIDTH if law_type.signed else _OUTLINED_BY_BITWIDTH
    return table[law_type.bitwidth]


def _is_smc(law_type) -> bool:
    return isinstance(law_type, types.Integer) and _LAW_BY_BITWIDTH[law_type.bitwidth] is smc_pd_law


def outlined(law):
    """``law`` as the kernel's cold paths take it: a built-in law's code becomes its unsigned
    code (:data:`OUTLINED_CODES`); anything else is returned as it is."""
    if isinstance(law, (np.int8, np.int16)):
        return OUTLINED_CODES[int(law)]
    return law


@inline_overload(outlined)
def _outlined_overload(law):
    if isinstance(law, types.Integer) and law.signed:
        cast = np.uint8 if law.bitwidth == 8 else np.uint16

        def impl_code(law):
            return cast(law)
        return impl_code

    def impl_same(law):
        return law
    return impl_same


@inline_overload(call_law)
def _call_law_overload(law, t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    if isinstance(law, (types.Integer, UserLawType)):
        builtin = _builtin(law) if isinstance(law, types.Integer) else _USER_LAWS[law.law_key]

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


@inline_overload(call_thrust_gradient)
def _call_thrust_gradient_overload(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
    if _is_smc(law):
        gradient = smc_pd_thrust_gradient if law.signed else _OUTLINED_THRUST_GRADIENT

        def impl_smc(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
            return gradient(t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd)
        return impl_smc

    def impl_none(law, t, x, c, sp, spdot, x0, cp, aux, gx, gsp, gspd):
        return False
    return impl_none


def law_argument(law):
    """What the kernel receives for ``law``: its built-in code, a :class:`UserLaw` for a
    Numba-compiled law with a key (:func:`user_law_key`), or the function itself."""
    for code, builtin in zip(LAW_CODES, BUILTIN_LAWS):
        if law is builtin:
            return code
    if not (hasattr(law, "py_func") and hasattr(law, "signatures")):
        return law
    if law not in _USER_LAW_ARGS:
        key = user_law_key(law)
        _USER_LAW_ARGS[law] = law if key is None else UserLaw(law, key)
    return _USER_LAW_ARGS[law]


def is_cacheable(law) -> bool:
    """Whether the kernel that runs ``law`` is cached on disk (a built-in or a keyed user law)."""
    arg = law_argument(law)
    return isinstance(arg, (np.integer, UserLaw))
