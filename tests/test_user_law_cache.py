"""A user law's compiled kernel is cached between processes (hiform._laws.UserLaw).

The key names the law by module, qualified name and a digest of its sources: these tests check
that it is stable where the code is, changes where the code changes, and refuses what a later
process could not find again; then that a cached kernel calling a law through the engine's own
``call_law`` is loaded, not compiled, by a second process (a small kernel: the engine's own
would take half a minute to compile; benchmarks/bench_compile.py times that one).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
import threading

import numba
import numpy as np

from hiform._laws import UserLaw, call_law, is_cacheable, law_argument, user_law_key

LAW = textwrap.dedent("""
    import numba
    from helper import boost

    GAIN = {gain}

    @numba.njit
    def law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
        u[0] = boost(GAIN * x[0])
""")
HELPER = "import numba\n\n@numba.njit\ndef boost(v):\n    return {factor} * v\n"


def _write(tmp_path, gain=2.0, factor=1.0):
    (tmp_path / "userlaw.py").write_text(LAW.format(gain=gain))
    (tmp_path / "helper.py").write_text(HELPER.format(factor=factor))


def _load(tmp_path, name="userlaw"):
    """Import tmp_path/NAME.py afresh, registered in sys.modules (as hiform imports a file)."""
    sys.path.insert(0, str(tmp_path))
    try:
        for mod in (name, "helper"):
            sys.modules.pop(mod, None)
        spec = importlib.util.spec_from_file_location(name, tmp_path / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module
    finally:
        sys.path.remove(str(tmp_path))


def test_the_key_is_stable_and_follows_the_law_and_what_it_calls(tmp_path):
    _write(tmp_path)
    key = user_law_key(_load(tmp_path).law)
    assert key.startswith("userlaw:law:")
    assert user_law_key(_load(tmp_path).law) == key  # the same sources: the same key
    _write(tmp_path, gain=3.0)
    assert user_law_key(_load(tmp_path).law) != key  # the law's file changed
    _write(tmp_path, factor=5.0)
    changed_helper = user_law_key(_load(tmp_path).law)
    assert changed_helper not in (key, None)  # a Numba function it calls changed
    _write(tmp_path)
    assert user_law_key(_load(tmp_path).law) == key


def test_laws_a_later_process_could_not_find_again_are_not_cached(tmp_path):
    _write(tmp_path)
    module = _load(tmp_path)
    del sys.modules["userlaw"]  # e.g. a file imported without registering it
    assert user_law_key(module.law) is None
    assert law_argument(module.law) is module.law and not is_cacheable(module.law)

    def make(values):
        @numba.njit
        def law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
            u[0] = values[0]
        return law

    a, b = make((1.0,)), make((2.0,))
    # A closure's values are part of its key; one that cannot be pickled is not cached.
    assert None not in (user_law_key(a), user_law_key(b)) and user_law_key(a) != user_law_key(b)
    lock = threading.Lock()

    @numba.njit
    def with_lock(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
        u[0] = 0.0 if lock is None else 1.0
    assert user_law_key(with_lock) is None
    assert isinstance(law_argument(a), UserLaw) and is_cacheable(a)


def test_a_user_law_runs_alike_through_its_key_and_as_itself():
    from hiform.examples.custom_pd import PD_PARAMS, pd_law_compiled

    keyed = law_argument(pd_law_compiled)
    assert isinstance(keyed, UserLaw) and keyed.key.startswith("hiform.examples.custom_pd:pd_law:")
    x = np.linspace(-0.3, 0.4, 12)
    outs = []
    for law in (keyed, pd_law_compiled):
        u = np.zeros(4)
        call_law(law, 0.0, x, np.zeros(0), np.ones(3), np.zeros(3), np.zeros(3),
                 np.array(PD_PARAMS), u, np.zeros(0), np.zeros(1))
        outs.append(u)
    np.testing.assert_array_equal(outs[0], outs[1])


KERNEL = textwrap.dedent("""
    import numba
    import numpy as np
    from hiform._laws import call_law

    @numba.njit(cache=True)
    def kernel(law, x):
        u = np.zeros(4)
        for _ in range(3):
            call_law(law, 0.0, x, x[:0], x[:3], x[:3], x[:3], x[:1], u, x[:0], x[:1])
            x[0] += u[0]
        return x[0]
""")
RUN = textwrap.dedent("""
    import json, sys
    import numpy as np
    import importlib.util
    sys.path.insert(0, sys.argv[1])
    import kernel
    from hiform._laws import law_argument
    spec = importlib.util.spec_from_file_location("userlaw", sys.argv[1] + "/userlaw.py")
    mod = importlib.util.module_from_spec(spec); sys.modules["userlaw"] = mod
    spec.loader.exec_module(mod)
    value = kernel.kernel(law_argument(mod.law), np.ones(12))
    print(json.dumps({"value": value, "hits": len(kernel.kernel.stats.cache_hits),
                      "misses": len(kernel.kernel.stats.cache_misses)}))
""")


def _fresh_process(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    out = subprocess.run([sys.executable, "-W", "error::Warning", "-c", RUN, str(tmp_path)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stderr == ""  # no warning of Numba's (nor any other) reaches the user
    return json.loads(out.stdout)


def test_a_second_process_loads_the_kernel_compiled_for_a_user_law(tmp_path):
    _write(tmp_path, gain=2.0)
    (tmp_path / "kernel.py").write_text(KERNEL)
    first = _fresh_process(tmp_path)
    assert (first["hits"], first["misses"]) == (0, 1)
    second = _fresh_process(tmp_path)
    assert (second["hits"], second["misses"]) == (1, 0)
    assert second["value"] == first["value"] == 27.0  # x0 = 1, tripled three times
    _write(tmp_path, gain=3.0)  # an edited law: compiled again, not the stale code
    third = _fresh_process(tmp_path)
    assert (third["hits"], third["misses"]) == (0, 1) and third["value"] == 64.0


def test_the_law_dispatch_is_typed_once_per_argument_types():
    # hiform._laws memoises Numba's typing of its inline overloads (it re-ran the SMC-PD law's
    # front end at every resolution); if a Numba release lays its templates out otherwise, the
    # memo silently goes away, and this says so.
    from numba.core.typing import templates as numba_templates

    from hiform._laws import call_thrust_gradient

    for func in (call_law, call_thrust_gradient):
        found = [t for value, fnty in numba_templates.builtin_registry.globals if value is func
                 for t in fnty.templates]
        assert found and all(getattr(t.generic, "_hiform_memo", False) for t in found)


@numba.njit
def _tiny_law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    u[0] = 3.0 * x[0] + t


def test_an_inlined_law_dispatch_is_not_compiled_on_its_own():
    # Numba compiles an inline overload's implementation in full before inlining it, machine
    # code nobody calls (for SMC-PD, the whole law once more); hiform._laws builds it typed
    # only. The kernel must still inline and run it, and its dispatchers must hold no code.
    from numba.core.typing import templates as numba_templates

    @numba.njit
    def kernel(law, x):
        z = np.zeros(3)
        u = np.zeros(4)
        call_law(law, 0.5, x, z, z, z, z, z, u, z, z)
        return u[0]

    x = np.arange(12.0) + 1.0
    for law in (_tiny_law, law_argument(_tiny_law)):
        assert kernel(law, x) == 3.0 * x[0] + 0.5
    templates = [t for value, fnty in numba_templates.builtin_registry.globals
                 if value is call_law for t in fnty.templates]
    built = [disp for t in templates for disp, _ in t._impl_cache.values() if disp is not None]
    assert built and all(getattr(t._build_impl, "_hiform_type_only", False) for t in templates)
    assert all(not disp.overloads for disp in built)
