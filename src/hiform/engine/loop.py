"""The compiled time loops: the only place where the closed loop of all drones is integrated.

One entry point per way of stepping, so that the first use of a law compiles only what its run
needs (Numba compiles a function on its first call, with what it calls):

* :func:`run_etd2` -- ETD2 on one thread, one pass per drone a step (:mod:`hiform.engine.etd2`);
  LQR-I's default.
* :func:`run_rosw` -- ROS34PW2 on one thread, one pass per drone a step, with the RK4 redo of
  the steps where a drone's law changes mode (:mod:`hiform.engine.rosw`); SMC-PD's default.
* :func:`run_staged` -- any of the three methods stage by stage over all drones: RK4 (its only
  form), and ETD2 or ROS34PW2 split over threads (the session-compiled kernel of
  :mod:`hiform.engine.threads`). The same arithmetic as the one-pass steps, bit for bit.

They release the GIL (``nogil``): :mod:`hiform.batch` runs blocks of samples on threads
of its own. Each returns ``(status, n_recorded, drone, step, component)`` (status codes of
:mod:`hiform.engine.rhs`) and advances ``z`` (N, ns) in place. Sample j of the record holds
output step ``j * record_every``.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from hiform._jit import inline_overload, njit
from hiform._laws import outlined
from hiform.engine.bundles import Eval, make_eval, make_scratch
from hiform.engine.etd2 import CORRECT, PREDICT, etd2_buffers, etd2_step
from hiform.engine.rhs import EVAL, STATUS_OK, check, eval_all, record
from hiform.engine.rk4 import rk4_steps
from hiform.engine.rosw import (ROSW_A21, ROSW_A31, ROSW_A32, ROSW_B1, ROSW_B2, ROSW_B3,
                                ROSW_B4, ROSW_C2, ROSW_C3, ROSW_G21, ROSW_G31, ROSW_G32,
                                ROSW_G41, ROSW_G42, ROSW_G43, ROSW_GAMMA, axpy, comb,
                                flag_mode_changes, lincomb, rosw_gradients, rosw_solve,
                                rosw_stage_rhs, rosw_step, rosw_work)

__all__ = ["run_etd2", "run_rosw", "run_staged", "staged_step", "Redo", "METHOD_CODES", "STAGED_METHODS"]

METHOD_CODES = {"etd2": 0, "rk4": 1, "rosw": 2}
"""The integrators by name, and their codes in :func:`run_staged`."""

Redo = namedtuple("Redo", ["mfb", "mtree", "need", "sel"])
"""ROS34PW2's RK4 redo at mode changes: ``mtree`` (N,) substeps for each drone's tree (a power
of two), ``mfb`` their maximum (the reference grid has ``2 mfb`` entries a step); ``need`` (N,)
bool and ``sel`` (N,) int64 the redo's scratch, allocated once per run."""


@njit(inline="always")
def _sample(k, s, timing, rec):
    """The record index of output step ``k``'s substep ``s``, or -1 when it is not recorded."""
    return rec if s == 0 and k % timing.record_every == 0 else -1


@njit(nogil=True)
def run_etd2(law, timing, z, drones, refs, lin, modes, out):
    """ETD2 on one thread (see the module docstring). The last sample is recorded by the first
    stage of one step more, whose result is dropped: the same arithmetic as an evaluation of
    every drone, without compiling one."""
    n, ns = z.shape
    s = make_scratch(ns, max(out.aux.shape[2], modes.slot + 1, 1))
    buf = etd2_buffers(n, ns)
    rec = 0
    for k in range(timing.n_out):
        for sub in range(timing.substeps):
            r = _sample(k, sub, timing, rec)
            etd2_step(law, k * timing.substeps + sub, timing.h, r, z, drones, refs.steps, lin,
                      modes, out, buf, s)
            if r >= 0:
                rec += 1
        status, drone, comp = check(z)
        if status != STATUS_OK:
            return status, rec, drone, k + 1, comp
    if timing.n_out % timing.record_every == 0:
        last = z.copy()
        etd2_step(law, timing.n_out * timing.substeps, timing.h, rec, last, drones, refs.steps,
                  lin, modes, out, buf, s)
        rec += 1
    return STATUS_OK, rec, -1, timing.n_out, -1


@njit(inline="always")
def _redo_flagged(law, t, gi, h, z, drones, grid, rw, redo, chunks, rk, s):
    """Redo the step from ``t`` with RK4 for the drones whose law changed mode within it (and
    their followers): ``redo.mtree[drone]`` substeps, a power of two dividing ``redo.mfb``;
    their leaders are integrated alongside for the setpoints only and keep their ROS34PW2
    step. No other drone is touched, so a drone's flight does not depend on drones that are
    not its leaders. Every other drone takes its ROS34PW2 result ``rw.D``."""
    n = z.shape[0]
    order, leader = drones.tree.order, drones.tree.leader
    flag, D, mtree, need, sel = rw.flag, rw.D, redo.mtree, redo.need, redo.sel
    for i in range(n):
        need[i] = flag[i]
    for j in range(n - 1, -1, -1):
        i = order[j]
        if need[i] and leader[i] >= 0:
            need[leader[i]] = True
    m = redo.mfb
    while m >= 1:
        nsel = 0
        for j in range(n):
            i = order[j]
            if need[i] and mtree[i] == m:
                sel[nsel] = i
                nsel += 1
        if nsel > 0:
            rk4_steps(law, t, gi, m, redo.mfb // m, h / m, z, sel[:nsel], chunks, drones,
                      grid, rk, s)
        m //= 2
    for i in range(n):
        if not need[i] or not flag[i]:
            for r in range(z.shape[1]):
                z[i, r] = D[i, r]


@njit(inline="always")
def _take_new_states(z, D):
    """``z = D`` (every drone took its ROS34PW2 step)."""
    for i in range(z.shape[0]):
        for r in range(z.shape[1]):
            z[i, r] = D[i, r]


@njit(inline="always")
def _rk4_work(ev, n, ns, na):
    """RK4's four evaluations and stage state; the first derivative is ``ev.F`` (the
    evaluation at the step's start), the stage inputs and diagnostics go to spare arrays."""
    e1 = make_eval(n, ns, na)
    return (Eval(ev.F, e1.U, e1.AUX, e1.sp), e1, Eval(np.zeros((n, ns)), e1.U, e1.AUX, e1.sp),
            Eval(np.zeros((n, ns)), e1.U, e1.AUX, e1.sp), np.zeros((n, ns)))


@njit(nogil=True)
def run_rosw(law, timing, z, drones, refs, modes, redo, chunks, out):
    """ROS34PW2 on one thread, with the RK4 redo at mode changes (see the module docstring)."""
    n, ns = z.shape
    na = max(out.aux.shape[2], modes.slot + 1, 1)
    s = make_scratch(ns, na)
    ev = make_eval(n, ns, na)
    rk = _rk4_work(ev, n, ns, na)
    rw = rosw_work(n, ns)
    h = timing.h
    rec = 0
    for k in range(timing.n_out):
        for sub in range(timing.substeps):
            gs = k * timing.substeps + sub
            r = _sample(k, sub, timing, rec)
            if rosw_step(law, gs, h, r, z, drones, refs, modes, ev, rw, out, s):
                _redo_flagged(outlined(law), gs * h, gs * refs.steps.per_step, h, z, drones,
                              refs.steps, rw, redo, chunks, rk, s)
            else:
                _take_new_states(z, rw.D)
            if r >= 0:
                rec += 1
        status, drone, comp = check(z)
        if status != STATUS_OK:
            return status, rec, drone, k + 1, comp
    if timing.n_out % timing.record_every == 0:
        eval_all(outlined(law), timing.n_out * timing.substeps * h, timing.n_out * timing.substeps
                 * refs.steps.per_step, z, drones, refs.steps, ev, s)
        record(rec, z, ev, out)
        rec += 1
    return STATUS_OK, rec, -1, timing.n_out, -1


@njit
def _rosw_staged_step(law, gs, h, z, drones, refs, modes, chunks, ev, rk, rw, s):
    """One ROS34PW2 step of all drones, stage by stage (``ev``: the evaluation at its start,
    done); new states in ``rw.D``, mode changes in ``rw.flag``. Returns whether any drone is
    flagged."""
    n = z.shape[0]
    t = gs * h
    steps, stages = refs.steps, refs.stages
    gi = gs * steps.per_step
    tree = drones.tree
    F0, AUX = ev.F, ev.AUX
    e1 = rk[1]
    F1, F2, A, D, flag = e1.F, rk[2].F, rk[4], rw.D, rw.flag
    K1, K2, K3, K4 = rw.K
    gh = ROSW_GAMMA * h
    check_modes = modes.n > 1
    rosw_gradients(law, t, gi, z, drones, steps, ev, rw, s)
    comb(D, 1, h, F0, 0.0, F0, 0.0, F0)
    rosw_solve(tree, rw, gh, D, K1)
    for r in range(flag.shape[0]):
        flag[r] = False
    for st in range(1, 4):
        if st == 1:
            axpy(A, z, K1, ROSW_A21)
            EVAL(law, t + ROSW_C2 * h, 2 * gs, A, chunks, drones, stages, e1, s)
            comb(F2, 1, ROSW_G21, K1, 0.0, K1, 0.0, K1)
        elif st == 2:
            lincomb(A, z, ROSW_A31, K1, ROSW_A32, K2)
            EVAL(law, t + ROSW_C3 * h, 2 * gs + 1, A, chunks, drones, stages, e1, s)
            comb(F2, 2, ROSW_G31, K1, ROSW_G32, K2, 0.0, K2)
        else:
            # alpha_4 = (0, 0, 1)
            axpy(A, z, K3, 1.0)
            EVAL(law, t + h, gi + steps.per_step, A, chunks, drones, steps, e1, s)
            comb(F2, 3, ROSW_G41, K1, ROSW_G42, K2, ROSW_G43, K3)
        if check_modes:
            flag_mode_changes(AUX, e1.AUX, modes.slot, flag)
        rosw_stage_rhs(tree, rw, h, F1, F2, D)
        rosw_solve(tree, rw, gh, D, rw.K[st])
    any_flag = False
    for j in range(n):
        i = tree.order[j]
        ld = tree.leader[i]
        if ld >= 0 and flag[ld]:
            flag[i] = True
        any_flag = any_flag or flag[i]
        for r in range(z.shape[1]):
            D[i, r] = z[i, r] + (ROSW_B1 * K1[i, r] + ROSW_B2 * K2[i, r]
                                 + ROSW_B3 * K3[i, r] + ROSW_B4 * K4[i, r])
    return any_flag


@njit(inline="always")
def _etd2_staged(law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
    """ETD2's two stages over all drones (the evaluation at the step's start is in ``ev``)."""
    ev, rk, _, mat, s = work
    A, e1 = rk[4], rk[1]
    PREDICT(chunks.bounds, z, ev.F, A, lin, modes, ev.AUX, mat, s.acc)
    t, gi = gs * h, gs * refs.steps.per_step
    EVAL(law, t + h, gi + refs.steps.per_step, A, chunks, drones, refs.steps, e1, s)
    CORRECT(chunks.bounds, z, ev.F, e1.F, A, rk[3].F, mat, lin, s.acc)


@njit(inline="always")
def _rk4_staged(law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
    """RK4's four stages over all drones."""
    _, rk, _, _, s = work
    rk4_steps(law, gs * h, gs * refs.steps.per_step, 1, 1, h, z, drones.tree.order, chunks, drones,
              refs.steps, rk, s)


@njit(inline="always")
def _rosw_staged(law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
    """ROS34PW2's four stages over all drones, and the RK4 redo of the flagged ones."""
    ev, rk, rw, _, s = work
    if _rosw_staged_step(law, gs, h, z, drones, refs, modes, chunks, ev, rk, rw, s):
        _redo_flagged(outlined(law), gs * h, gs * refs.steps.per_step, h, z, drones, refs.steps, rw,
                      redo, chunks, rk, s)
    else:
        _take_new_states(z, rw.D)


_STAGED = (_etd2_staged, _rk4_staged, _rosw_staged)

STAGED_METHODS = (np.int8(0), np.int16(1), np.int32(2))
"""The :data:`METHOD_CODES` as :func:`run_staged` takes them: typed, so that each method gets
a kernel of its own (as the laws' codes, :mod:`hiform._laws`)."""

_STAGED_BY_BITWIDTH = {np.dtype(type(code)).itemsize * 8: step for code, step in zip(STAGED_METHODS, _STAGED)}


def staged_step(method, law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
    """Step ``gs`` of ``method`` (a code of :data:`STAGED_METHODS`) over all drones; ``work``
    is ``(ev, rk, rw, mat, s)`` of :func:`run_staged`. Compiled, the code's type selects the
    method; in plain Python (``NUMBA_DISABLE_JIT``) its value does."""
    _STAGED[int(method)](law, gs, h, z, drones, refs, lin, modes, redo, chunks, work)


@inline_overload(staged_step)
def _staged_step_overload(method, law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
    step = _STAGED_BY_BITWIDTH[method.bitwidth]

    def impl(method, law, gs, h, z, drones, refs, lin, modes, redo, chunks, work):
        step(law, gs, h, z, drones, refs, lin, modes, redo, chunks, work)
    return impl


@njit(nogil=True)
def run_staged(law, method, timing, z, drones, refs, lin, modes, redo, chunks, out):
    """Any method (:data:`METHOD_CODES`) stage by stage over all drones: each step evaluates
    every drone at its start (``EVAL``: on the threads of ``chunks`` in the session-compiled
    kernel), records it, then takes the method's stages (:func:`staged_step`). ``method`` is a
    code of :data:`STAGED_METHODS`, whose type selects the method when the kernel compiles: one
    kernel per method, with only that method's stages compiled into it."""
    n, ns = z.shape
    na = max(out.aux.shape[2], modes.slot + 1, 1)
    s = make_scratch(ns, na)
    ev = make_eval(n, ns, na)
    rk = _rk4_work(ev, n, ns, na)
    rw = rosw_work(n if method == 2 else 0, ns)
    work = (ev, rk, rw, np.zeros(n, dtype=np.int64), s)
    h = timing.h
    rec = 0
    for k in range(timing.n_out + 1):
        for sub in range(timing.substeps):
            gs = k * timing.substeps + sub
            t = gs * h
            gi = gs * refs.steps.per_step
            EVAL(law, t, gi, z, chunks, drones, refs.steps, ev, s)
            if _sample(k, sub, timing, rec) >= 0:
                record(rec, z, ev, out)
                rec += 1
            if k == timing.n_out:
                break
            staged_step(method, law, gs, h, z, drones, refs, lin, modes, redo, chunks, work)
        if k == timing.n_out:
            break
        status, drone, comp = check(z)
        if status != STATUS_OK:
            return status, rec, drone, k + 1, comp
    return STATUS_OK, rec, -1, timing.n_out, -1
