r"""ETD2: a two-stage exponential Rosenbrock-type step with a frozen linear part.

Exact for the linear stiff part and second order overall. With ``L`` the closed-loop Jacobian
of one drone's own augmented state (one matrix per class of identical drones, and per
controller mode, e.g. which SMC channels are saturated) and :math:`\varphi_1, \varphi_2` the
usual phi functions,

.. math::

    a = z_n + h\varphi_1(hL) F(z_n), \qquad
    z_{n+1} = a + h\varphi_2(hL)\,[F(a) - F(z_n) - L (a - z_n)].

The coupling to the leader is treated explicitly, which keeps every drone's step local. The
stiff rate loops of LQR-I (poles near -2.2e4 1/s) are then stable at h = 0.01 s. The matrices
(ns x ns, ns = 16 for LQR-I) are stored dense and transposed, and multiplied column by column:
a contiguous multiply-add the compiler vectorises (the three products took 230 ns a drone step
as sparse rows, 170 ns so, although 70 % of the entries are 0).

On one thread each drone's whole step is done at once, leaders first (:func:`etd2_step`: one
pass over memory a step instead of four; 100,000 drones 420 -> 350 ns a drone step); split over
threads the step runs stage by stage over all drones (:func:`etd2_predict` and
:func:`etd2_correct` between two evaluations), with the same arithmetic, bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from hiform._jit import njit
from hiform.dynamics import X
from hiform.engine.bundles import Linear, Modes
from hiform.engine.rhs import drone_rhs, record_drone

__all__ = ["etd2_step", "etd2_predict", "etd2_correct", "etd2_buffers",
           "etd2_predict_serial", "etd2_correct_serial", "etd2_predict_threaded",
           "etd2_correct_threaded", "PREDICT", "CORRECT"]


@njit(inline="always")
def _matvec_t(MT, m, v, acc):
    """``acc = M v`` for the matrix number ``m`` stored transposed (``MT[m, c, r] = M[r, c]``).

    Column by column, so the inner loop is a contiguous multiply-add that the compiler
    vectorises; each ``acc[r]`` still sums its terms in column order.
    """
    ns = acc.shape[0]
    for r in range(ns):
        acc[r] = 0.0
    for c in range(ns):
        vc = v[c]
        for r in range(ns):
            acc[r] += MT[m, c, r] * vc


@njit(inline="always")
def _matvec_t_row(MT, m, v, i, acc):
    """:func:`_matvec_t` on row ``i`` of a 2-D ``v`` (a row view would cost a reference count
    per drone in the loop)."""
    ns = acc.shape[0]
    for r in range(ns):
        acc[r] = 0.0
    for c in range(ns):
        vc = v[i, c]
        for r in range(ns):
            acc[r] += MT[m, c, r] * vc


@njit(inline="always")
def etd2_buffers(n, ns):
    """``(LS, VS)`` of :func:`etd2_step`: leaders' stage positions and velocities (N, 12) and one
    drone's state, stage state and derivative (3, ns)."""
    return np.zeros((n, 12)), np.zeros((3, ns))


@njit(internal=True)
def etd2_step(law, gs, h, rec, z, drones, grid, lin, modes, out, buf, s):
    """Step ``gs`` (from ``t = gs h``) of all drones on one thread, each drone done at once,
    leaders first; records the step's start as sample ``rec`` of ``out`` when ``rec >= 0``.

    The same arithmetic as :func:`~hiform.engine.rhs.eval_range` + :func:`etd2_predict` +
    :func:`~hiform.engine.rhs.eval_range` + :func:`etd2_correct` (bit for bit), in one pass:
    a drone's followers only need its position and velocity at the two stages, kept in
    ``LS = buf[0]`` (N, 12), so large formations stream through memory once a step.
    """
    LS, VS = buf
    n, ns = z.shape
    nc = ns - 12
    t = gs * h
    gi = gs * grid.per_step
    tree = drones.tree
    order, leader, ref_id, offset, x0 = tree.order, tree.leader, tree.ref_id, tree.offset, tree.x0
    ref_r, ref_rd = grid.r, grid.rd
    cls, LT, E1T, E2T = lin.cls, lin.LT, lin.E1T, lin.E2T
    n_modes, mode_slot = modes.n, modes.slot
    xb, cb, fx, fc, spb, spdb, x0b, ab, acc = s.x, s.c, s.fx, s.fc, s.sp, s.spd, s.x0, s.aux, s.acc
    vz, va, vf = VS[0], VS[1], VS[2]
    ub, ubuf = s.u, s.ubuf
    cp, params, gain = drones.cp, drones.plant.params, drones.plant.gain
    amp, onset = drones.dist.amp, drones.dist.onset
    for j in range(n):
        i = order[j]
        ld = leader[i]
        for k in range(3):
            x0b[k] = x0[i, k]
        for r in range(ns):
            vz[r] = z[i, r]
        m = 0
        # Stage 0: F(z_n) at t; stage 1: F(a) at t + h, a = z_n + h phi1(hL) F(z_n).
        for stage in range(2):
            v = vz if stage == 0 else va
            g = gi + stage * grid.per_step
            if ld < 0:
                r = ref_id[i]
                for k in range(3):
                    spb[k] = ref_r[r, g, k]
                    spdb[k] = ref_rd[r, g, k]
            else:
                for k in range(3):
                    spb[k] = LS[ld, 6 * stage + k] + offset[i, k]
                    spdb[k] = LS[ld, 6 * stage + 3 + k]
            for k in range(12):
                xb[k] = v[k]
            for k in range(nc):
                cb[k] = v[12 + k]
            drone_rhs(law, t + stage * h, xb, cb, spb, spdb, x0b, cp[i], params[i], gain[i],
                      amp[i], onset[i], ub, fx, fc, ab, ubuf)
            for k in range(3):
                LS[i, 6 * stage + k] = v[X + k]
                LS[i, 6 * stage + 3 + k] = fx[X + k]
            if stage == 0:
                if rec >= 0:
                    record_drone(rec, i, vz, ub, spb, ab, out)
                for k in range(12):
                    vf[k] = fx[k]
                for k in range(nc):
                    vf[12 + k] = fc[k]
                m = cls[i] * n_modes
                if n_modes > 1:
                    m += int(ab[mode_slot])
                _matvec_t(E1T, m, vf, acc)
                for r in range(ns):
                    va[r] = vz[r] + acc[r]
        # Corrector z += (a - z) + h phi2(hL) [F(a) - F(z_n) - L (a - z)].
        for r in range(ns):
            va[r] -= vz[r]
        _matvec_t(LT, m, va, acc)
        for k in range(12):
            vf[k] = fx[k] - vf[k] - acc[k]
        for k in range(nc):
            vf[12 + k] = fc[k] - vf[12 + k] - acc[12 + k]
        _matvec_t(E2T, m, vf, acc)
        for r in range(ns):
            z[i, r] = vz[r] + (va[r] + acc[r])


@njit
def etd2_predict(lo, hi, z, F0, A, lin, modes, AUX, mat, acc):
    """Stage 1 for drones ``lo:hi``: ``A = z + h phi1(hL) F0``; stores each drone's matrix
    number in ``mat``."""
    ns = z.shape[1]
    cls, E1T = lin.cls, lin.E1T
    for i in range(lo, hi):
        m = cls[i] * modes.n
        if modes.n > 1:
            m += int(AUX[i, modes.slot])
        mat[i] = m
        _matvec_t_row(E1T, m, F0, i, acc)
        for r in range(ns):
            A[i, r] = z[i, r] + acc[r]


@njit
def etd2_correct(lo, hi, z, F0, F1, A, D, mat, lin, acc):
    """Stage 2 for drones ``lo:hi``: ``z += (A - z) + h phi2(hL) [F1 - F0 - L (A - z)]``.

    One pass per drone (its rows of ``A`` and ``D`` are used as scratch), so that large
    formations stream through memory once.
    """
    ns = z.shape[1]
    LT, E2T = lin.LT, lin.E2T
    for i in range(lo, hi):
        m = mat[i]
        for r in range(ns):
            A[i, r] -= z[i, r]
        _matvec_t_row(LT, m, A, i, acc)
        for r in range(ns):
            D[i, r] = F1[i, r] - F0[i, r] - acc[r]
        _matvec_t_row(E2T, m, D, i, acc)
        for r in range(ns):
            z[i, r] += A[i, r] + acc[r]


@njit(parallel=True)
def _etd2_predict_par(bounds, z, F0, A, lin, modes, AUX, mat):
    cls, LT, E1T, E2T = lin
    n_modes, slot = modes
    for c in prange(bounds.shape[0] - 1):
        etd2_predict(bounds[c], bounds[c + 1], z, F0, A, Linear(cls, LT, E1T, E2T),
                     Modes(n_modes, slot), AUX, mat, np.empty(z.shape[1]))


@njit(parallel=True)
def _etd2_correct_par(bounds, z, F0, F1, A, D, mat, lin):
    cls, LT, E1T, E2T = lin
    for c in prange(bounds.shape[0] - 1):
        etd2_correct(bounds[c], bounds[c + 1], z, F0, F1, A, D, mat, Linear(cls, LT, E1T, E2T),
                     np.empty(z.shape[1]))


@njit
def etd2_predict_threaded(bounds, z, F0, A, lin, modes, AUX, mat, acc):
    """:func:`etd2_predict` of all drones, split over threads by ``bounds``."""
    if bounds.shape[0] > 2:
        _etd2_predict_par(bounds, z, F0, A, lin, modes, AUX, mat)
    else:
        etd2_predict(0, z.shape[0], z, F0, A, lin, modes, AUX, mat, acc)


@njit
def etd2_predict_serial(bounds, z, F0, A, lin, modes, AUX, mat, acc):
    """:func:`etd2_predict` of all drones on one thread (``bounds`` ignored)."""
    etd2_predict(0, z.shape[0], z, F0, A, lin, modes, AUX, mat, acc)


@njit
def etd2_correct_threaded(bounds, z, F0, F1, A, D, mat, lin, acc):
    """:func:`etd2_correct` of all drones, split over threads by ``bounds``."""
    if bounds.shape[0] > 2:
        _etd2_correct_par(bounds, z, F0, F1, A, D, mat, lin)
    else:
        etd2_correct(0, z.shape[0], z, F0, F1, A, D, mat, lin, acc)


@njit
def etd2_correct_serial(bounds, z, F0, F1, A, D, mat, lin, acc):
    """:func:`etd2_correct` of all drones on one thread (``bounds`` ignored)."""
    etd2_correct(0, z.shape[0], z, F0, F1, A, D, mat, lin, acc)


PREDICT = etd2_predict_serial
CORRECT = etd2_correct_serial
"""The staged ETD2 stages frozen into :func:`hiform.engine.loop.run_staged` when it compiles:
serial here, threaded in the session-compiled kernel (see :data:`hiform.engine.rhs.EVAL`)."""
