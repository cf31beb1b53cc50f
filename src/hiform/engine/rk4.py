"""Classic fixed-step RK4, for comparisons, non-stiff laws, and ROS34PW2's redo at mode changes.

The stages are evaluated stage by stage over the drones (selected ones, whole trees, leaders
first), through :data:`hiform.engine.rhs.EVAL` (serial in the cached kernel, threaded in the
session-compiled one, :mod:`hiform.engine.threads`).
"""

from __future__ import annotations

from hiform._jit import njit
from hiform.engine.bundles import Drones, Tree
from hiform.engine.rhs import EVAL, eval_range

__all__ = ["rk4_steps"]


@njit(inline="always")
def _eval_sel(law, t, gi, z, sel, chunks, drones, grid, ev, s):
    """:data:`EVAL` on all drones (``sel`` is then ``order``), else serially on ``sel``
    (whole trees, leaders first)."""
    if sel.shape[0] == z.shape[0]:
        EVAL(law, t, gi, z, chunks, drones, grid, ev, s)
    else:
        tree = drones.tree
        sub = Drones(Tree(sel, tree.leader, tree.ref_id, tree.offset, tree.x0), drones.cp,
                     drones.plant, drones.dist)
        eval_range(law, t, gi, z, 0, sel.shape[0], ev.F, False, sub, grid, ev, s)


@njit(internal=True)
def _axpy_sel(sel, out, z, F, a):
    """``out = z + a F`` on the rows ``sel``."""
    for q in range(sel.shape[0]):
        i = sel[q]
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + a * F[i, r]


@njit(inline="always")
def rk4_steps(law, t, gq, m, stride, h, z, sel, chunks, drones, grid, work, s):
    """``m`` RK4 steps of size ``h`` from time ``t`` for the drones ``sel``, on the reference
    grid from index ``gq``, ``2 stride`` indices per step.

    ``work = (e0, e1, e2, e3, A)``: four :data:`~hiform.engine.bundles.Eval` s (their ``F`` the
    stage derivatives; ``e0.F`` holds F(t, z) on entry) and a stage-state array ``A`` (N, ns).
    """
    e0, e1, e2, e3, A = work
    F0, F1, F2, F3 = e0.F, e1.F, e2.F, e3.F
    ns = z.shape[1]
    for j in range(m):
        tj = t + j * h
        g0 = gq + 2 * stride * j
        if j > 0:
            _eval_sel(law, tj, g0, z, sel, chunks, drones, grid, e0, s)
        _axpy_sel(sel, A, z, F0, 0.5 * h)
        _eval_sel(law, tj + 0.5 * h, g0 + stride, A, sel, chunks, drones, grid, e1, s)
        _axpy_sel(sel, A, z, F1, 0.5 * h)
        _eval_sel(law, tj + 0.5 * h, g0 + stride, A, sel, chunks, drones, grid, e2, s)
        _axpy_sel(sel, A, z, F2, h)
        _eval_sel(law, tj + h, g0 + 2 * stride, A, sel, chunks, drones, grid, e3, s)
        for q in range(sel.shape[0]):
            i = sel[q]
            for r in range(ns):
                z[i, r] += h / 6.0 * (F0[i, r] + 2.0 * F1[i, r] + 2.0 * F2[i, r] + F3[i, r])
