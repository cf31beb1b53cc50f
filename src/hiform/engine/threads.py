"""Kernel variants compiled in the session: threaded stages, user laws, plain Python.

The engine's modules are cached on disk, with serial stage evaluations only (a cached function
that calls Numba's parallel code was seen to segfault when another process loaded it from the
cache). Two other variants are made by executing the very same sources again, with their
imports of each other redirected to the copies:

* ``"threaded"``: compiled in the session, not cached, with the threaded stage functions
  (:func:`hiform.engine.rhs.eval_threaded`, :func:`hiform.engine.etd2.etd2_predict_threaded`,
  ...); for one formation split over threads, and for the user laws compiled with Numba that
  have no cache key (:func:`hiform._laws.user_law_key`: a kernel specialised on the function
  object itself cannot be cached, numba issue #6264). A user law with a key runs in the cached
  kernel like the built-in ones.
* ``"python"``: plain Python (the decorators do nothing), for user laws that are not Numba
  functions.
"""

from __future__ import annotations

import builtins
import importlib.util
import types

__all__ = ["kernel_variant", "ENGINE_MODULES"]

ENGINE_MODULES = ("hiform.engine.rhs", "hiform.engine.etd2", "hiform.engine.rk4",
                  "hiform.engine.rosw", "hiform.engine.loop", "hiform.engine.sampled")
"""The modules of the time loop, in import order (:mod:`hiform.engine.bundles` is shared)."""

_VARIANTS: dict[str, types.SimpleNamespace] = {}


def _jit_shim(kind: str) -> types.ModuleType:
    """A stand-in for :mod:`hiform._jit` whose ``njit`` compiles without the disk cache, or
    does nothing (its ``inline_overload`` is the real one: an overload is typed, never cached)."""
    from hiform._jit import inline_overload

    shim = types.ModuleType(f"hiform._jit_{kind}")
    shim.inline_overload = inline_overload
    if kind == "python":
        shim.njit = lambda fn=None, **kw: fn if fn is not None else (lambda f: f)
    else:
        import numba

        from hiform._jit import numba_options

        def njit(fn=None, **options):
            options = numba_options(**options)
            options.pop("cache", None)
            return numba.njit(**options)(fn) if fn is not None else numba.njit(**options)
        shim.njit = njit
    return shim


def _quiet_first_class_functions() -> None:
    """Keep Numba's note that first-class function types are experimental (drawn by every user
    law passed to the session-compiled kernel) from hiform's users; only that note."""
    import warnings

    from numba.core.errors import NumbaExperimentalFeatureWarning

    warnings.filterwarnings("ignore", message="First-class function type feature is experimental",
                            category=NumbaExperimentalFeatureWarning)


def _build(kind: str) -> types.SimpleNamespace:
    _quiet_first_class_functions()
    copies: dict[str, types.ModuleType] = {"hiform._jit": _jit_shim(kind)}

    def redirected_import(name, globals=None, locals=None, fromlist=(), level=0):
        if name in copies:
            return copies[name]
        return builtins.__import__(name, globals, locals, fromlist, level)

    builtins_copy = dict(builtins.__dict__, __import__=redirected_import)
    for name in ENGINE_MODULES:
        spec = importlib.util.find_spec(name)
        mod = types.ModuleType(f"{name}_{kind}")
        mod.__dict__["__builtins__"] = builtins_copy
        exec(compile(spec.loader.get_source(name), spec.origin, "exec"), mod.__dict__)
        if kind == "threaded" and name == "hiform.engine.rhs":
            mod.EVAL = mod.eval_threaded
        if kind == "threaded" and name == "hiform.engine.etd2":
            mod.PREDICT, mod.CORRECT = mod.etd2_predict_threaded, mod.etd2_correct_threaded
        copies[name] = mod
    return types.SimpleNamespace(**{name.rsplit(".", 1)[1]: copies[name] for name in ENGINE_MODULES},
                                 kind=kind)


def kernel_variant(kind: str) -> types.SimpleNamespace:
    """The engine's modules as ``.rhs``, ``.etd2``, ``.rk4``, ``.rosw``, ``.loop``, ``.sampled``: ``"cached"``
    (the modules themselves), ``"threaded"`` or ``"python"`` (see the module docstring); built
    once per process."""
    if kind not in _VARIANTS:
        if kind == "cached":
            from hiform.engine import etd2, loop, rhs, rk4, rosw, sampled
            _VARIANTS[kind] = types.SimpleNamespace(rhs=rhs, etd2=etd2, rk4=rk4, rosw=rosw,
                                                    loop=loop, sampled=sampled, kind=kind)
        else:
            _VARIANTS[kind] = _build(kind)
    return _VARIANTS[kind]
