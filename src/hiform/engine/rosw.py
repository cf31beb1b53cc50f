r"""ROS34PW2 (Rang & Angermann, BIT 45, 2005), linearly implicit on the stiff thrust gradient.

A four-stage L-stable Rosenbrock-W method of order 3. SMC-PD's stiffness (about 2.7e3 1/s)
sits in one scalar loop: inside its boundary layer the thrust feeds the vertical speed back
through :math:`-K_T m s_T/(\beta_T \cos\theta\cos\phi)`. With :math:`a = \partial \dot v_z /
\partial T` of the plant and ``g`` the gradient of that term
(:func:`hiform._laws.call_thrust_gradient`), the step's matrix is the rank-one
:math:`W = I - \gamma h\, e_{v_z} a\, g^T`, plus the same term's dependence on the leader's
state, which is lower triangular along the hierarchy: one forward sweep in ``order`` with
Sherman-Morrison per drone solves it exactly, for the cost of a few dot products. The rest of
the Jacobian (below about 40 1/s) stays explicit, which a W-method allows without losing its
order. Where a drone's law changes mode within a step (a sliding variable enters or leaves its
boundary layer, a kink of the right-hand side that a fixed step cannot resolve) that drone and
its followers redo the step with RK4 substeps (:mod:`hiform.engine.loop`); on the paper's step
case that is 22 of 2,500 steps. Laws without a stiff gradient run ROS34PW2 explicitly (``W = I``).

On one thread each drone's four stages are done at once, leaders first (:func:`rosw_step`;
paper step 50 -> 44 ms); split over threads the step goes stage by stage
(``_rosw_staged_step`` of :mod:`hiform.engine.loop`, run by :func:`~hiform.engine.loop.run_staged`),
with the same arithmetic, bit for bit.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from hiform._jit import njit
from hiform._laws import call_law, call_thrust_gradient
from hiform.dynamics import PHI, PSI, THETA, VX, VY, VZ, X
from hiform.engine.rhs import drone_rhs, record_drone

__all__ = ["ROSW_GAMMA", "ROSW_C2", "ROSW_C3", "RoswWork", "rosw_work", "rosw_step",
           "rosw_gradients", "rosw_solve", "rosw_stage_rhs", "coupling_row", "stiff_rates",
           "tree_ids"]

# Stage coefficients alpha_ij, gamma_ij and weights b_i.
ROSW_GAMMA = 0.435866521508459
ROSW_A21 = 0.87173304301691801
ROSW_A31, ROSW_A32 = 0.84457060015369423, -0.11299064236484185
ROSW_G21 = -0.87173304301691801
ROSW_G31, ROSW_G32 = -0.90338057013044082, 0.054180672388095326
ROSW_G41, ROSW_G42, ROSW_G43 = 0.24212380706095346, -1.2232505839045147, 0.54526025533510214
ROSW_B1, ROSW_B2, ROSW_B3, ROSW_B4 = (0.24212380706095346, -1.2232505839045147,
                                      1.5452602553351020, 0.435866521508459)
ROSW_C2 = ROSW_A21
ROSW_C3 = ROSW_A31 + ROSW_A32

RoswWork = namedtuple("RoswWork", ["K", "RA", "RG", "RSP", "RSPD", "RC", "LSR", "D", "flag",
                                   "VS"])
"""ROS34PW2's per-run arrays: the stage solutions ``K = (K1, K2, K3, K4)`` (N, ns) each; per
drone ``RA`` (N,) = d(vz')/dT of the plant (0 where the law has no stiff gradient), the thrust
term's gradient w.r.t. the drone's own state ``RG`` (N, ns), its setpoint ``RSP`` and setpoint
velocity ``RSPD`` (N, 3), and w.r.t. its leader's state ``RC`` (N, ns); the leaders' stage
positions and velocities ``LSR`` (N, 24); the new states ``D`` (N, ns); the mode-change
``flag`` (N,); one drone's stage state and right-hand side ``VS`` (3, ns)."""


@njit(inline="always")
def rosw_work(n, ns):
    """A zeroed :data:`RoswWork` for ``n`` drones of ``ns`` states."""
    K = (np.zeros((n, ns)), np.zeros((n, ns)), np.zeros((n, ns)), np.zeros((n, ns)))
    return RoswWork(K, np.zeros(n), np.zeros((n, ns)), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.zeros((n, ns)), np.zeros((n, 24)), np.zeros((n, ns)),
                    np.zeros(n, dtype=np.bool_), np.zeros((3, ns)))


@njit(inline="always")
def coupling_row(z, ld, i, RSP, RSPD, RC):
    """``RC[i]``: derivative of drone i's stiff thrust term w.r.t. its leader's state ``z[ld]``,
    through the setpoint (the leader's position) and its velocity (the leader's world velocity,
    Eq. 5, differentiated in the leader's body velocities and angles)."""
    vx, vy, vz = z[ld, VX], z[ld, VY], z[ld, VZ]
    ct, st = math.cos(z[ld, THETA]), math.sin(z[ld, THETA])
    cp, sp = math.cos(z[ld, PHI]), math.sin(z[ld, PHI])
    cs, ss = math.cos(z[ld, PSI]), math.sin(z[ld, PSI])
    w0, w1, w2 = RSPD[i, 0], RSPD[i, 1], RSPD[i, 2]
    for r in range(z.shape[1]):
        RC[i, r] = 0.0
    RC[i, VX] = w0 * cs * ct + w1 * ss * ct + w2 * st
    RC[i, VY] = (w0 * (-ss * cp + cs * st * sp) + w1 * (cs * cp + ss * st * sp) - w2 * ct * sp)
    RC[i, VZ] = (w0 * (ss * sp + cs * st * cp) + w1 * (-cs * sp + ss * st * cp) - w2 * ct * cp)
    RC[i, THETA] = (w0 * (-vx * cs * st + vy * cs * ct * sp + vz * cs * ct * cp)
                    + w1 * (-vx * ss * st + vy * ss * ct * sp + vz * ss * ct * cp)
                    + w2 * (vx * ct + vy * st * sp + vz * st * cp))
    RC[i, PHI] = (w0 * (vy * (ss * sp + cs * st * cp) + vz * (ss * cp - cs * st * sp))
                  + w1 * (vy * (-cs * sp + ss * st * cp) + vz * (-cs * cp - ss * st * sp))
                  + w2 * (-vy * ct * cp + vz * ct * sp))
    RC[i, PSI] = (w0 * (-vx * ss * ct + vy * (-cs * cp - ss * st * sp) + vz * (cs * sp - ss * st * cp))
                  + w1 * (vx * cs * ct + vy * (-ss * cp + cs * st * sp) + vz * (ss * sp + cs * st * cp)))
    RC[i, X] = RSP[i, 0]
    RC[i, X + 1] = RSP[i, 1]
    RC[i, X + 2] = RSP[i, 2]


@njit(inline="always")
def _gradient(law, t, x, c, sp, spd, x0, cp, aux, gx, gsp, gspd, i, RG, RSP, RSPD):
    """The law's stiff thrust gradient, stored in row ``i`` of ``RG``, ``RSP``, ``RSPD``; False
    (nothing written) where the law has none. The buffers are handed over explicitly, as to
    :func:`hiform.engine.rhs.drone_rhs` (and for the same measured reason)."""
    if not call_thrust_gradient(law, t, x, c, sp, spd, x0, cp, aux, gx, gsp, gspd):
        return False
    for k in range(gx.shape[0]):
        RG[i, k] = gx[k]
    for k in range(3):
        RSP[i, k] = gsp[k]
        RSPD[i, k] = gspd[k]
    return True


@njit
def rosw_gradients(law, t, gi, z, drones, grid, ev, rw, s):
    """Every drone's stiff thrust gradient at the step's start (``ev``: the evaluation there)."""
    n, ns = z.shape
    nc = ns - 12
    tree = drones.tree
    order, leader, ref_id, x0 = tree.order, tree.leader, tree.ref_id, tree.x0
    F0, AUX, sp = ev.F, ev.AUX, ev.sp
    RA, RG, RSP, RSPD, RC = rw.RA, rw.RG, rw.RSP, rw.RSPD, rw.RC
    na = AUX.shape[1]
    for j in range(n):
        i = order[j]
        ld = leader[i]
        for k in range(3):
            s.sp[k] = sp[i, k]
            s.spd[k] = grid.rd[ref_id[i], gi, k] if ld < 0 else F0[ld, X + k]
            s.x0[k] = x0[i, k]
        for k in range(12):
            s.x[k] = z[i, k]
        for k in range(nc):
            s.c[k] = z[i, 12 + k]
        for k in range(na):
            s.aux[k] = AUX[i, k]
        RA[i] = 0.0
        if _gradient(law, t, s.x, s.c, s.sp, s.spd, s.x0, drones.cp[i], s.aux, s.gx, s.gsp, s.gspd,
                     i, RG, RSP, RSPD):
            RA[i] = -drones.plant.gain[i] / drones.plant.params[i, 0]
            if ld >= 0:
                coupling_row(z, ld, i, RSP, RSPD, RC)


@njit(inline="always")
def _solve_row(i, ld, RA, RG, RC, gh, K):
    """Drone ``i``'s row of :func:`rosw_solve`, in place: ``K[i]`` holds its right-hand side on
    entry (``ld``: its leader, whose row is already solved)."""
    ns = K.shape[1]
    a = RA[i]
    if a != 0.0:
        if ld >= 0:
            acc = 0.0
            for r in range(ns):
                acc += RC[i, r] * K[ld, r]
            K[i, VZ] += gh * a * acc
        acc = 0.0
        for r in range(ns):
            acc += RG[i, r] * K[i, r]
        K[i, VZ] += gh * a * acc / (1.0 - gh * a * RG[i, VZ])


@njit(internal=True)
def _solve_drone(i, ld, RA, RG, RC, gh, v, K):
    """:func:`_solve_row` from drone ``i``'s right-hand side ``v`` (ns,)."""
    for r in range(v.shape[0]):
        K[i, r] = v[r]
    _solve_row(i, ld, RA, RG, RC, gh, K)


@njit
def rosw_solve(tree, rw, gh, V, K):
    """``K = W^{-1} V`` for the rank-one-per-drone, lower-triangular ``W`` (module docstring)."""
    n, ns = V.shape
    order, leader = tree.order, tree.leader
    RA, RG, RC = rw.RA, rw.RG, rw.RC
    for j in range(n):
        i = order[j]
        for r in range(ns):
            K[i, r] = V[i, r]
        _solve_row(i, leader[i], RA, RG, RC, gh, K)


@njit
def rosw_stage_rhs(tree, rw, h, F, S, V):
    """``V = h F + h J S`` with the stiff Jacobian ``J`` (only the vz rows are non-zero)."""
    n, ns = V.shape
    RA, RG, RC, leader = rw.RA, rw.RG, rw.RC, tree.leader
    for i in range(n):
        for r in range(ns):
            V[i, r] = h * F[i, r]
    for i in range(n):
        a = RA[i]
        if a != 0.0:
            acc = 0.0
            for r in range(ns):
                acc += RG[i, r] * S[i, r]
            ld = leader[i]
            if ld >= 0:
                for r in range(ns):
                    acc += RC[i, r] * S[ld, r]
            V[i, VZ] += h * a * acc


@njit
def lincomb(out, z, c1, K1, c2, K2):
    """``out = z + c1 K1 + c2 K2``."""
    for i in range(z.shape[0]):
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + c1 * K1[i, r] + c2 * K2[i, r]


@njit
def axpy(out, z, F, a):
    """``out = z + a F``."""
    for i in range(z.shape[0]):
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + a * F[i, r]


@njit
def comb(out, n_terms, c1, K1, c2, K2, c3, K3):
    """``out = c1 K1 + c2 K2 + c3 K3``, its first ``n_terms`` terms."""
    for i in range(out.shape[0]):
        for r in range(out.shape[1]):
            v = c1 * K1[i, r]
            if n_terms > 1:
                v += c2 * K2[i, r]
            if n_terms > 2:
                v += c3 * K3[i, r]
            out[i, r] = v


@njit
def flag_mode_changes(AUX, AUX1, mode_slot, flag):
    """Flag every drone whose law mode differs between ``AUX`` and ``AUX1``."""
    for i in range(AUX.shape[0]):
        if AUX[i, mode_slot] != AUX1[i, mode_slot]:
            flag[i] = True


@njit(inline="always")
def _gamma_comb(st, K1, K2, K3, i, r):
    """Entry ``(i, r)`` of stage ``st``'s gamma combination (:func:`comb` in the staged step)."""
    if st == 1:
        return ROSW_G21 * K1[i, r]
    if st == 2:
        return ROSW_G31 * K1[i, r] + ROSW_G32 * K2[i, r]
    return ROSW_G41 * K1[i, r] + ROSW_G42 * K2[i, r] + ROSW_G43 * K3[i, r]


@njit(internal=True)
def rosw_step(law, gs, h, rec, z, drones, refs, modes, ev, rw, out, s):
    """Step ``gs`` (from ``t = gs h``) of all drones on one thread, each drone's four stages at
    once, leaders first; records the step's start as sample ``rec`` of ``out`` when ``rec >= 0``.

    The same arithmetic as the staged step of :func:`hiform.engine.loop.run_staged` (bit for
    bit), in one pass over the drones:
    a drone's stages need only its leader's stage states (its positions and velocities, kept in
    ``rw.LSR``) and stage solutions ``rw.K``. Writes the new states to ``rw.D`` (``z`` is left
    as it was, for a redo), the evaluation at the step's start to ``ev`` and the mode-change
    ``rw.flag`` of every drone (set too when its leader's is). Returns whether any drone is
    flagged.
    """
    n, ns = z.shape
    nc = ns - 12
    t = gs * h
    step_r, step_rd, per_step = refs.steps
    stage_r, stage_rd = refs.stages.r, refs.stages.rd
    gi = gs * per_step
    tree = drones.tree
    order, leader, ref_id, offset, x0 = tree.order, tree.leader, tree.ref_id, tree.offset, tree.x0
    F0, U, AUX, sp = ev.F, ev.U, ev.AUX, ev.sp
    K1, K2, K3, K4 = rw.K
    LSR, D, flag = rw.LSR, rw.D, rw.flag
    RA, RG, RSP, RSPD, RC = rw.RA, rw.RG, rw.RSP, rw.RSPD, rw.RC
    check_modes = modes.n > 1
    mode_slot = modes.slot
    na = AUX.shape[1]
    xb, cb, fx, fc, spb, spdb, x0b, ub, ab = s.x, s.c, s.fx, s.fc, s.sp, s.spd, s.x0, s.u, s.aux
    gx, gsp, gspd = s.gx, s.gsp, s.gspd
    cp, gain, params = drones.cp, drones.plant.gain, drones.plant.params
    amp, onset, ubuf = drones.dist.amp, drones.dist.onset, s.ubuf
    va, vv = rw.VS[0], rw.VS[1]
    gh = ROSW_GAMMA * h
    any_flag = False
    for j in range(n):
        i = order[j]
        ld = leader[i]
        for k in range(3):
            x0b[k] = x0[i, k]
        flag[i] = False
        for st in range(4):
            # Stage state, time and reference row (alpha_4 = (0, 0, 1)).
            if st == 0:
                for r in range(ns):
                    va[r] = z[i, r]
                ts, g, rr, rrd = t, gi, step_r, step_rd
            elif st == 1:
                for r in range(ns):
                    va[r] = z[i, r] + ROSW_A21 * K1[i, r]
                ts, g, rr, rrd = t + ROSW_C2 * h, 2 * gs, stage_r, stage_rd
            elif st == 2:
                for r in range(ns):
                    va[r] = z[i, r] + ROSW_A31 * K1[i, r] + ROSW_A32 * K2[i, r]
                ts, g, rr, rrd = t + ROSW_C3 * h, 2 * gs + 1, stage_r, stage_rd
            else:
                for r in range(ns):
                    va[r] = z[i, r] + K3[i, r]
                ts, g, rr, rrd = t + h, gi + per_step, step_r, step_rd
            if ld < 0:
                rid = ref_id[i]
                for k in range(3):
                    spb[k] = rr[rid, g, k]
                    spdb[k] = rrd[rid, g, k]
            else:
                for k in range(3):
                    spb[k] = LSR[ld, 6 * st + k] + offset[i, k]
                    spdb[k] = LSR[ld, 6 * st + 3 + k]
            for k in range(12):
                xb[k] = va[k]
            for k in range(nc):
                cb[k] = va[12 + k]
            drone_rhs(law, ts, xb, cb, spb, spdb, x0b, cp[i], params[i], gain[i], amp[i], onset[i],
                      ub, fx, fc, ab, ubuf)
            for k in range(3):
                LSR[i, 6 * st + k] = va[X + k]
                LSR[i, 6 * st + 3 + k] = fx[X + k]
            if st == 0:
                for k in range(12):
                    F0[i, k] = fx[k]
                for k in range(nc):
                    F0[i, 12 + k] = fc[k]
                for k in range(4):
                    U[i, k] = ub[k]
                for k in range(na):
                    AUX[i, k] = ab[k]
                for k in range(3):
                    sp[i, k] = spb[k]
                if rec >= 0:
                    record_drone(rec, i, va, ub, spb, ab, out)
                # The stiff thrust gradient at the step's start (rosw_gradients). xb, cb hold
                # the state still, but copying it again made the step 1.7x faster here (the
                # compiler then keeps the law's inputs apart from what it wrote).
                for k in range(12):
                    xb[k] = va[k]
                for k in range(nc):
                    cb[k] = va[12 + k]
                RA[i] = 0.0
                if _gradient(law, t, xb, cb, spb, spdb, x0b, cp[i], ab, gx, gsp, gspd, i, RG, RSP,
                             RSPD):
                    RA[i] = -gain[i] / params[i, 0]
                    if ld >= 0:
                        coupling_row(z, ld, i, RSP, RSPD, RC)
                for r in range(ns):
                    vv[r] = h * F0[i, r]
                _solve_drone(i, ld, RA, RG, RC, gh, vv, K1)
                continue
            if check_modes and AUX[i, mode_slot] != ab[mode_slot]:
                flag[i] = True
            # Stage right-hand side h F + h J S (rosw_stage_rhs) into the stage's K, S the gamma
            # combination of the earlier stage solutions (the drone's and its leader's), then
            # the solve.
            for k in range(12):
                vv[k] = h * fx[k]
            for k in range(nc):
                vv[12 + k] = h * fc[k]
            a = RA[i]
            if a != 0.0:
                acc = 0.0
                for r in range(ns):
                    acc += RG[i, r] * _gamma_comb(st, K1, K2, K3, i, r)
                if ld >= 0:
                    for r in range(ns):
                        acc += RC[i, r] * _gamma_comb(st, K1, K2, K3, ld, r)
                vv[VZ] += h * a * acc
            # (Three call sites: choosing the array at run time made the step 1.5x slower.)
            if st == 1:
                _solve_drone(i, ld, RA, RG, RC, gh, vv, K2)
            elif st == 2:
                _solve_drone(i, ld, RA, RG, RC, gh, vv, K3)
            else:
                _solve_drone(i, ld, RA, RG, RC, gh, vv, K4)
        if ld >= 0 and flag[ld]:
            flag[i] = True
        any_flag = any_flag or flag[i]
        for r in range(ns):
            D[i, r] = z[i, r] + (ROSW_B1 * K1[i, r] + ROSW_B2 * K2[i, r]
                                 + ROSW_B3 * K3[i, r] + ROSW_B4 * K4[i, r])
    return any_flag


@njit
def stiff_rates(law, cp, plant, gain, ns, na):
    """Rate [1/s] of each drone's stiff thrust loop at hover (0 for laws without one)."""
    n = cp.shape[0]
    x = np.zeros(12)
    c = np.zeros(ns - 12)
    zero3 = np.zeros(3)
    u = np.zeros(4)
    cdot = np.zeros(ns - 12)
    aux = np.zeros(max(na, 1))
    gx = np.zeros(ns)
    gsp = np.zeros(3)
    gspd = np.zeros(3)
    rate = np.zeros(n)
    for i in range(n):
        call_law(law, 0.0, x, c, zero3, zero3, zero3, cp[i], u, cdot, aux)
        if call_thrust_gradient(law, 0.0, x, c, zero3, zero3, zero3, cp[i], aux, gx, gsp, gspd):
            rate[i] = abs(gain[i] / plant[i, 0] * gx[VZ])
    return rate


def tree_ids(leader):
    """The tree of every drone: the index of its root (NumPy, by pointer jumping: each pass
    halves the distance to the root, so a tree of depth d takes about log2(d) passes)."""
    leader = np.asarray(leader)
    up = np.where(leader < 0, np.arange(leader.shape[0]), leader)
    while True:
        nxt = up[up]
        if np.array_equal(nxt, up):
            return up
        up = nxt
