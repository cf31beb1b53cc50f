"""The compiled time loop: the only place where the closed loop of all drones is integrated.

Every array is plain (Numba does not compile dataclasses); :mod:`hiform.simulation` converts the
public objects once, at its edge. The per-drone augmented state is ``z = [x (12), c (nc)]``:
the plant state and the controller memory. The hot loops index arrays element by element and
copy each drone's rows into small scratch buffers: a Numba array view costs a reference-count
update, which in this loop cost more than the arithmetic.

Integrators (``method``):

* ``0`` -- ETD2: a two-stage exponential Rosenbrock-type step with a frozen linear part,
  exact for the linear stiff part and second order overall. With ``L`` the closed-loop Jacobian
  of one drone's own augmented state (one matrix per class of identical drones, and per
  controller mode, e.g. which SMC channels are saturated) and :math:`\\varphi_1, \\varphi_2` the
  usual phi functions,

  .. math::

      a = z_n + h\\varphi_1(hL) F(z_n), \\qquad
      z_{n+1} = a + h\\varphi_2(hL)\\,[F(a) - F(z_n) - L (a - z_n)].

  The coupling to the leader is treated explicitly, which keeps every drone's step local.
  The stiff rate loops of LQR-I (poles near -2.2e4 1/s) are then stable at h = 0.01 s. The
  matrices (ns x ns, ns = 16 for LQR-I) are stored dense and transposed, and multiplied column
  by column: a contiguous multiply-add the compiler vectorises (the three products took 230 ns
  a drone step as sparse rows, 170 ns so, although 70 % of the entries are 0). On one thread
  each drone's whole step is done at once, leaders first (:func:`_etd2_fused`: one pass over
  memory a step instead of four; 100,000 drones 420 -> 350 ns a drone step); split over threads
  the step runs stage by stage over all drones, with the same arithmetic.
* ``1`` -- classic fixed-step RK4 (for comparisons and non-stiff laws).
* ``2`` -- ROS34PW2 (Rang & Angermann 2005), a four-stage L-stable Rosenbrock-W method of
  order 3, linearly implicit on the law's *stiff thrust gradient* only. SMC-PD's stiffness
  (about 2.7e3 1/s) sits in one scalar loop: inside its boundary layer the thrust feeds the
  vertical speed back through :math:`-K_T m s_T/(\\beta_T \\cos\\theta\\cos\\phi)`. With
  :math:`a = \\partial \\dot v_z / \\partial T` of the plant and ``g`` the gradient of that term
  (:func:`hiform._laws.call_thrust_gradient`), the step's matrix is the rank-one
  :math:`W = I - \\gamma h\\, e_{v_z} a\\, g^T`, plus the same term's dependence on the leader's
  state, which is lower triangular along the hierarchy: one forward sweep in ``order`` with
  Sherman-Morrison per drone solves it exactly, for the cost of a few dot products. The rest of
  the Jacobian (below about 40 1/s) stays explicit, which a W-method allows without losing its
  order. Where a drone's law changes mode within a step (a sliding variable enters or leaves its
  boundary layer, a kink of the right-hand side that a fixed step cannot resolve) that drone and
  its followers redo the step with RK4 substeps, as many as keep RK4 stable on the fast loop
  (chosen by the caller per tree); on the paper's step case that is 22 of 2,500 steps.
  Laws without a stiff gradient run ROS34PW2 explicitly (``W = I``). On one thread each drone's
  four stages are done at once, leaders first (:func:`_rosw_fused`; paper step 50 -> 44 ms);
  split over threads the step goes stage by stage, with the same arithmetic.

The reference grids: ``ref_r``/``ref_rd`` hold every ``h / (2 mfb)`` (``mfb = 1`` for methods 0
and 1: every half step); ``ref_sr``/``ref_srd`` the two interior stage times of each ROS34PW2
step (``2 * step`` and ``2 * step + 1``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from hiform._jit import njit
from hiform._laws import call_law, call_thrust_gradient
from hiform.dynamics import derivatives_into

__all__ = ["run_kernel", "drone_rhs"]

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_RANGE = 2

# ROS34PW2 (Rang & Angermann, BIT 45, 2005): stage coefficients alpha_ij, gamma_ij, weights b_i.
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


@njit(inline="always")
def drone_rhs(law, t, x, c, sp, spdot, x0, cp, p, gain, dist_amp, dist_onset, u, fx, fc, aux, ubuf):
    """Closed-loop derivative of one drone: ``fx`` (12,) plant, ``fc`` (nc,) controller memory.

    The commanded input is written to ``u``; the plant receives ``T gain + S(t)`` (robustness cases).
    """
    call_law(law, t, x, c, sp, spdot, x0, cp, u, fc, aux)
    ubuf[0] = u[0] * gain
    if t >= dist_onset - 1e-9:
        ubuf[0] += dist_amp
    ubuf[1] = u[1]
    ubuf[2] = u[2]
    ubuf[3] = u[3]
    derivatives_into(x, ubuf, p, fx)


@njit
def make_scratch(ns, na):
    """Per-drone scratch buffers of the stage functions, allocated once per run (and thread):
    nothing in the time loop allocates (an allocation per step cost up to 0.5 us each)."""
    nc = ns - 12
    return (np.zeros(12), np.zeros(nc), np.zeros(12), np.zeros(nc), np.zeros(3), np.zeros(3),
            np.zeros(3), np.zeros(4), np.zeros(max(na, 1)), np.zeros(4), np.zeros(ns),
            np.zeros(3), np.zeros(3), np.zeros(ns))


@njit
def _eval_range(law, t, gi, z, order, lo, hi, wv, use_wv, leader, ref_id, offset, x0, cp, plant,
                gain, dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr):
    """Closed-loop derivative ``F`` of drones ``order[lo:hi]`` at time ``t`` (reference index ``gi``).

    A follower's setpoint velocity is its leader's world velocity: ``wv[leader]`` when ``use_wv``,
    else the leader's position derivative ``F[leader, 9:12]`` (Eq. 5), already computed because
    ``order`` visits leaders before followers. Every drone sees the states of the same instant.
    """
    n, ns = z.shape
    nc = ns - 12
    na = AUX.shape[1]
    xb, cb, fx, fc, spb, spdb, x0b = scr[0], scr[1], scr[2], scr[3], scr[4], scr[5], scr[6]
    ub, ab, ubuf = scr[7], scr[8], scr[9]
    for j in range(lo, hi):
        i = order[j]
        ld = leader[i]
        if ld < 0:
            r = ref_id[i]
            for k in range(3):
                spb[k] = ref_r[r, gi, k]
                spdb[k] = ref_rd[r, gi, k]
        else:
            for k in range(3):
                spb[k] = z[ld, 9 + k] + offset[i, k]
                spdb[k] = wv[ld, k] if use_wv else F[ld, 9 + k]
        for k in range(3):
            sp[i, k] = spb[k]
            x0b[k] = x0[i, k]
        for k in range(12):
            xb[k] = z[i, k]
        for k in range(nc):
            cb[k] = z[i, 12 + k]
        drone_rhs(law, t, xb, cb, spb, spdb, x0b, cp[i], plant[i], gain[i], dist_amp[i],
                  dist_onset[i], ub, fx, fc, ab, ubuf)
        for k in range(12):
            F[i, k] = fx[k]
        for k in range(nc):
            F[i, 12 + k] = fc[k]
        for k in range(4):
            U[i, k] = ub[k]
        for k in range(na):
            AUX[i, k] = ab[k]


@njit
def _eval_all(law, t, gi, z, order, leader, ref_id, offset, x0, cp, plant, gain, dist_amp,
              dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr):
    """Closed-loop derivative ``F`` (N, ns) of all drones at time ``t``, on one thread."""
    _eval_range(law, t, gi, z, order, 0, z.shape[0], F, False, leader, ref_id, offset, x0, cp,
                plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr)


@njit
def _world_velocity_range(z, lo, hi, wv):
    """World velocity (Eq. 5) of drones ``lo:hi``, by element access."""
    for i in range(lo, hi):
        vx, vy, vz = z[i, 0], z[i, 1], z[i, 2]
        ct, st = math.cos(z[i, 6]), math.sin(z[i, 6])
        cp, sp = math.cos(z[i, 7]), math.sin(z[i, 7])
        cs, ss = math.cos(z[i, 8]), math.sin(z[i, 8])
        wv[i, 0] = vx * cs * ct + vy * (-ss * cp + cs * st * sp) + vz * (ss * sp + cs * st * cp)
        wv[i, 1] = vx * ss * ct + vy * (cs * cp + ss * st * sp) + vz * (-cs * sp + ss * st * cp)
        wv[i, 2] = vx * st - vy * ct * sp - vz * ct * cp


@njit(parallel=True)
def _eval_chunks(law, t, gi, z, order, bounds, wv, leader, ref_id, offset, x0, cp, plant, gain,
                 dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp):
    """:func:`_eval_all` on ``len(bounds) - 1`` threads, each taking a contiguous chunk of drones."""
    nch = bounds.shape[0] - 1
    for c in prange(nch):
        _world_velocity_range(z, bounds[c], bounds[c + 1], wv)
    for c in prange(nch):
        scr = make_scratch(z.shape[1], AUX.shape[1])
        _eval_range(law, t, gi, z, order, bounds[c], bounds[c + 1], wv, True, leader, ref_id,
                    offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX,
                    sp, scr)


@njit
def _eval_threaded(law, t, gi, z, order, bounds, wv, leader, ref_id, offset, x0, cp, plant, gain,
                   dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr):
    """:func:`_eval_all`, or on several threads when ``bounds`` has more than one chunk."""
    if bounds.shape[0] <= 2:
        _eval_all(law, t, gi, z, order, leader, ref_id, offset, x0, cp, plant, gain, dist_amp,
                  dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr)
    else:
        _eval_chunks(law, t, gi, z, order, bounds, wv, leader, ref_id, offset, x0, cp, plant,
                     gain, dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp)


@njit
def _eval_serial(law, t, gi, z, order, bounds, wv, leader, ref_id, offset, x0, cp, plant, gain,
                 dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr):
    """:func:`_eval_all` with :func:`_eval_threaded`'s signature (``bounds`` ignored)."""
    _eval_all(law, t, gi, z, order, leader, ref_id, offset, x0, cp, plant, gain, dist_amp,
              dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr)


@njit
def _check(z):
    """``(status, drone, component)``: the first drone that is non-finite or out of range."""
    n = z.shape[0]
    for i in range(n):
        for k in range(z.shape[1]):
            if not math.isfinite(z[i, k]):
                return STATUS_NONFINITE, i, k
        if abs(z[i, 6]) > 1.5:
            return STATUS_RANGE, i, 6
        if abs(z[i, 7]) > 1.5:
            return STATUS_RANGE, i, 7
        for k in range(3):
            if abs(z[i, k]) > 1e3:
                return STATUS_RANGE, i, k
            if abs(z[i, 3 + k]) > 1e4:
                return STATUS_RANGE, i, 3 + k
            if abs(z[i, 9 + k]) > 1e6:
                return STATUS_RANGE, i, 9 + k
    return STATUS_OK, -1, -1


@njit(inline="always")
def _matvec_t(MT, m, v, i, acc):
    """``acc = M v[i]`` for the matrix number ``m`` stored transposed (``MT[m, c, r] = M[r, c]``).

    Column by column, so the inner loop is a contiguous multiply-add that the compiler
    vectorises; each ``acc[r]`` still sums its terms in column order.
    """
    ns = acc.shape[0]
    for r in range(ns):
        acc[r] = 0.0
    for c in range(ns):
        vc = v[i, c]
        for r in range(ns):
            acc[r] += MT[m, c, r] * vc


@njit
def _record(rec, z, U, sp, AUX, out_z, out_u, out_sp, out_aux):
    n, ns = z.shape
    for i in range(n):
        for k in range(ns):
            out_z[rec, i, k] = z[i, k]
        for k in range(4):
            out_u[rec, i, k] = U[i, k]
        for k in range(3):
            out_sp[rec, i, k] = sp[i, k]
        for k in range(out_aux.shape[2]):
            out_aux[rec, i, k] = AUX[i, k]


@njit
def _etd_predict(lo, hi, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc):
    """ETD2 stage 1 for drones ``lo:hi``: ``a = z + h phi1(hL) F(z)``; stores each drone's matrix."""
    ns = z.shape[1]
    for i in range(lo, hi):
        m = cls[i] * n_modes
        if n_modes > 1:
            m += int(AUX[i, mode_slot])
        mat[i] = m
        _matvec_t(E1T, m, F0, i, acc)
        for r in range(ns):
            A[i, r] = z[i, r] + acc[r]


@njit
def _etd_correct(lo, hi, z, F0, F1, A, D, mat, LT, E2T, acc):
    """ETD2 stage 2 for drones ``lo:hi``: ``z += (a - z) + h phi2(hL) [F(a) - F(z) - L (a - z)]``.

    One pass per drone (its rows of ``A`` and ``D`` are used as scratch), so that large
    formations stream through memory once.
    """
    ns = z.shape[1]
    for i in range(lo, hi):
        m = mat[i]
        for r in range(ns):
            A[i, r] -= z[i, r]
        _matvec_t(LT, m, A, i, acc)
        for r in range(ns):
            D[i, r] = F1[i, r] - F0[i, r] - acc[r]
        _matvec_t(E2T, m, D, i, acc)
        for r in range(ns):
            z[i, r] += A[i, r] + acc[r]


@njit
def _axpy(lo, hi, out, z, F, a):
    """``out = z + a F`` on rows ``lo:hi``."""
    for i in range(lo, hi):
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + a * F[i, r]


@njit(inline="always")
def _coupling_row(z, ld, i, RSP, RSPD, RC):
    """``RC[i]``: derivative of drone i's stiff thrust term w.r.t. its leader's state ``z[ld]``,
    through the setpoint (the leader's position) and its velocity (the leader's world velocity,
    Eq. 5, differentiated in the leader's body velocities and angles)."""
    vx, vy, vz = z[ld, 0], z[ld, 1], z[ld, 2]
    ct, st = math.cos(z[ld, 6]), math.sin(z[ld, 6])
    cp, sp = math.cos(z[ld, 7]), math.sin(z[ld, 7])
    cs, ss = math.cos(z[ld, 8]), math.sin(z[ld, 8])
    w0, w1, w2 = RSPD[i, 0], RSPD[i, 1], RSPD[i, 2]
    for r in range(z.shape[1]):
        RC[i, r] = 0.0
    RC[i, 0] = w0 * cs * ct + w1 * ss * ct + w2 * st
    RC[i, 1] = (w0 * (-ss * cp + cs * st * sp) + w1 * (cs * cp + ss * st * sp) - w2 * ct * sp)
    RC[i, 2] = (w0 * (ss * sp + cs * st * cp) + w1 * (-cs * sp + ss * st * cp) - w2 * ct * cp)
    RC[i, 6] = (w0 * (-vx * cs * st + vy * cs * ct * sp + vz * cs * ct * cp)
                + w1 * (-vx * ss * st + vy * ss * ct * sp + vz * ss * ct * cp)
                + w2 * (vx * ct + vy * st * sp + vz * st * cp))
    RC[i, 7] = (w0 * (vy * (ss * sp + cs * st * cp) + vz * (ss * cp - cs * st * sp))
                + w1 * (vy * (-cs * sp + ss * st * cp) + vz * (-cs * cp - ss * st * sp))
                + w2 * (-vy * ct * cp + vz * ct * sp))
    RC[i, 8] = (w0 * (-vx * ss * ct + vy * (-cs * cp - ss * st * sp) + vz * (cs * sp - ss * st * cp))
                + w1 * (vx * cs * ct + vy * (-ss * cp + cs * st * sp) + vz * (ss * sp + cs * st * cp)))
    RC[i, 9] = RSP[i, 0]
    RC[i, 10] = RSP[i, 1]
    RC[i, 11] = RSP[i, 2]


@njit
def _rosw_gradients(law, t, gi, z, order, leader, ref_id, x0, cp, plant, gain, ref_rd, F0, AUX,
                    sp, RA, RG, RSP, RSPD, RC, scr):
    """Per drone: ``RA`` = d(vz')/dT of the plant (0 if the law has no stiff gradient here), the
    law's thrust gradient w.r.t. its own state ``RG`` and w.r.t. its leader's state ``RC`` (from
    the gradients w.r.t. setpoint ``RSP`` and setpoint velocity ``RSPD``)."""
    n, ns = z.shape
    nc = ns - 12
    na = AUX.shape[1]
    xb, cb, spb, spdb, x0b, ab = scr[0], scr[1], scr[4], scr[5], scr[6], scr[8]
    gx, gsp, gspd = scr[10], scr[11], scr[12]
    for j in range(n):
        i = order[j]
        ld = leader[i]
        for k in range(3):
            spb[k] = sp[i, k]
            spdb[k] = ref_rd[ref_id[i], gi, k] if ld < 0 else F0[ld, 9 + k]
            x0b[k] = x0[i, k]
        for k in range(12):
            xb[k] = z[i, k]
        for k in range(nc):
            cb[k] = z[i, 12 + k]
        for k in range(na):
            ab[k] = AUX[i, k]
        RA[i] = 0.0
        if call_thrust_gradient(law, t, xb, cb, spb, spdb, x0b, cp[i], ab, gx, gsp, gspd):
            RA[i] = -gain[i] / plant[i, 0]
            for k in range(ns):
                RG[i, k] = gx[k]
            for k in range(3):
                RSP[i, k] = gsp[k]
                RSPD[i, k] = gspd[k]
            if ld >= 0:
                _coupling_row(z, ld, i, RSP, RSPD, RC)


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
            rate[i] = abs(gain[i] / plant[i, 0] * gx[2])
    return rate


@njit
def tree_ids(order, leader):
    """The tree of every drone: the index of its root."""
    tree = np.zeros(order.shape[0], dtype=np.int64)
    for j in range(order.shape[0]):
        i = order[j]
        tree[i] = i if leader[i] < 0 else tree[leader[i]]
    return tree


@njit(inline="always")
def _rosw_solve_row(i, ld, RA, RG, RC, gh, K):
    """Drone ``i``'s row of :func:`_rosw_solve`, in place: ``K[i]`` holds its right-hand side on
    entry (``ld``: its leader, whose row is already solved)."""
    ns = K.shape[1]
    a = RA[i]
    if a != 0.0:
        if ld >= 0:
            acc = 0.0
            for r in range(ns):
                acc += RC[i, r] * K[ld, r]
            K[i, 2] += gh * a * acc
        acc = 0.0
        for r in range(ns):
            acc += RG[i, r] * K[i, r]
        K[i, 2] += gh * a * acc / (1.0 - gh * a * RG[i, 2])


@njit(inline="always")
def _rosw_solve_drone(i, ld, RA, RG, RC, gh, v, K):
    """:func:`_rosw_solve_row` from drone ``i``'s right-hand side ``v`` (ns,)."""
    for r in range(v.shape[0]):
        K[i, r] = v[r]
    _rosw_solve_row(i, ld, RA, RG, RC, gh, K)


@njit
def _rosw_solve(order, leader, z, RA, RG, RC, gh, V, K):
    """``K = W^{-1} V`` for the rank-one-per-drone, lower-triangular ``W`` (module docstring)."""
    n, ns = z.shape
    for j in range(n):
        i = order[j]
        for r in range(ns):
            K[i, r] = V[i, r]
        _rosw_solve_row(i, leader[i], RA, RG, RC, gh, K)


@njit
def _rosw_stage_rhs(order, leader, z, RA, RG, RC, h, F, S, V):
    """``V = h F + h J S`` with the stiff Jacobian ``J`` (only the vz rows are non-zero)."""
    n, ns = z.shape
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
            V[i, 2] += h * a * acc


@njit
def _lincomb(out, z, c1, K1, c2, K2):
    """``out = z + c1 K1 + c2 K2``."""
    for i in range(z.shape[0]):
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + c1 * K1[i, r] + c2 * K2[i, r]


@njit
def _comb(out, n_terms, c1, K1, c2, K2, c3, K3):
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
def _flag_mode_changes(AUX, AUX1, mode_slot, flag):
    """Flag every drone whose law mode differs between ``AUX`` and ``AUX1``."""
    for i in range(AUX.shape[0]):
        if AUX[i, mode_slot] != AUX1[i, mode_slot]:
            flag[i] = True


@njit(parallel=True)
def _etd_predict_par(bounds, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc):
    for c in prange(bounds.shape[0] - 1):
        _etd_predict(bounds[c], bounds[c + 1], z, F0, A, cls, n_modes, mode_slot, AUX, mat,
                     E1T, np.empty(z.shape[1]))


@njit(parallel=True)
def _etd_correct_par(bounds, z, F0, F1, A, D, mat, LT, E2T, acc):
    for c in prange(bounds.shape[0] - 1):
        _etd_correct(bounds[c], bounds[c + 1], z, F0, F1, A, D, mat, LT, E2T,
                     np.empty(z.shape[1]))


@njit
def _etd_predict_threaded(bounds, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc):
    if bounds.shape[0] > 2:
        _etd_predict_par(bounds, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc)
    else:
        _etd_predict(0, z.shape[0], z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc)


@njit
def _etd_predict_serial(bounds, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc):
    _etd_predict(0, z.shape[0], z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, acc)


@njit
def _etd_correct_threaded(bounds, z, F0, F1, A, D, mat, LT, E2T, acc):
    if bounds.shape[0] > 2:
        _etd_correct_par(bounds, z, F0, F1, A, D, mat, LT, E2T, acc)
    else:
        _etd_correct(0, z.shape[0], z, F0, F1, A, D, mat, LT, E2T, acc)


@njit
def _etd_correct_serial(bounds, z, F0, F1, A, D, mat, LT, E2T, acc):
    _etd_correct(0, z.shape[0], z, F0, F1, A, D, mat, LT, E2T, acc)


@njit(inline="always")
def _matvec_t1(MT, m, v, acc):
    """:func:`_matvec_t` on a vector ``v`` (ns,): the same sums in the same order."""
    ns = acc.shape[0]
    for r in range(ns):
        acc[r] = 0.0
    for c in range(ns):
        vc = v[c]
        for r in range(ns):
            acc[r] += MT[m, c, r] * vc


@njit
def _etd2_fused(law, t, gi, q, h, do_rec, rec, z, order, leader, ref_id, offset, x0, cp, plant,
                gain, dist_amp, dist_onset, ref_r, ref_rd, cls, n_modes, mode_slot, LT, E1T, E2T,
                LS, out_z, out_u, out_sp, out_aux, scr, VS):
    """One ETD2 step of all drones on one thread, each drone done at once, leaders first.

    The same arithmetic as :func:`_eval_range` + :func:`_etd_predict` + :func:`_eval_range` +
    :func:`_etd_correct` (bit for bit), in one pass over the drones instead of four: a drone's
    followers only need its position and velocity at the two stages, kept in ``LS`` (N, 12),
    so large formations stream through memory once a step. Records the step's start when
    ``do_rec`` (sample ``rec``). ``VS`` (3, ns): the drone's state, stage state and derivative.
    """
    n, ns = z.shape
    nc = ns - 12
    xb, cb, fx, fc, spb, spdb, x0b = scr[0], scr[1], scr[2], scr[3], scr[4], scr[5], scr[6]
    ub, ab, ubuf, acc = scr[7], scr[8], scr[9], scr[13]
    vz, va, vf = VS[0], VS[1], VS[2]
    nrec_aux = out_aux.shape[2]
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
            g = gi + stage * q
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
            drone_rhs(law, t + stage * h, xb, cb, spb, spdb, x0b, cp[i], plant[i], gain[i],
                      dist_amp[i], dist_onset[i], ub, fx, fc, ab, ubuf)
            for k in range(3):
                LS[i, 6 * stage + k] = v[9 + k]
                LS[i, 6 * stage + 3 + k] = fx[9 + k]
            if stage == 0:
                if do_rec:
                    for k in range(ns):
                        out_z[rec, i, k] = vz[k]
                    for k in range(4):
                        out_u[rec, i, k] = ub[k]
                    for k in range(3):
                        out_sp[rec, i, k] = spb[k]
                    for k in range(nrec_aux):
                        out_aux[rec, i, k] = ab[k]
                for k in range(12):
                    vf[k] = fx[k]
                for k in range(nc):
                    vf[12 + k] = fc[k]
                m = cls[i] * n_modes
                if n_modes > 1:
                    m += int(ab[mode_slot])
                _matvec_t1(E1T, m, vf, acc)
                for r in range(ns):
                    va[r] = vz[r] + acc[r]
        # Corrector z += (a - z) + h phi2(hL) [F(a) - F(z_n) - L (a - z)].
        for r in range(ns):
            va[r] -= vz[r]
        _matvec_t1(LT, m, va, acc)
        for k in range(12):
            vf[k] = fx[k] - vf[k] - acc[k]
        for k in range(nc):
            vf[12 + k] = fc[k] - vf[12 + k] - acc[12 + k]
        _matvec_t1(E2T, m, vf, acc)
        for r in range(ns):
            z[i, r] = vz[r] + (va[r] + acc[r])


@njit
def _rosw_fused(law, t, gi, q, gs, h, do_rec, rec, z, order, leader, ref_id, offset, x0, cp,
                plant, gain, dist_amp, dist_onset, ref_r, ref_rd, ref_sr, ref_srd, check_modes,
                mode_slot, F0, U, AUX, sp, K1, K2, K3, K4, RA, RG, RSP, RSPD, RC, LSR, D, flag,
                out_z, out_u, out_sp, out_aux, scr, VS):
    """One ROS34PW2 step of all drones on one thread, each drone's four stages at once.

    The same arithmetic as the staged step of :func:`run_kernel` (bit for bit), in one pass
    over the drones, leaders first: a drone's stages need only its leader's stage states (its
    positions and velocities, kept in ``LSR`` (N, 24)) and stage solutions ``K1..K4``. Writes
    the new states to ``D`` (``z`` is left as it was, for a redo), ``F0``, ``U``, ``AUX``, ``sp``
    at the step's start and the mode-change ``flag`` of every drone (set too when its leader's
    is); records the step's start when ``do_rec``. Returns whether any drone is flagged.
    """
    n, ns = z.shape
    nc = ns - 12
    na = AUX.shape[1]
    xb, cb, fx, fc, spb, spdb, x0b = scr[0], scr[1], scr[2], scr[3], scr[4], scr[5], scr[6]
    ub, ab, ubuf, gx, gsp, gspd = scr[7], scr[8], scr[9], scr[10], scr[11], scr[12]
    va, vv = VS[0], VS[1]
    nrec_aux = out_aux.shape[2]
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
                ts, g, rr, rrd = t, gi, ref_r, ref_rd
            elif st == 1:
                for r in range(ns):
                    va[r] = z[i, r] + ROSW_A21 * K1[i, r]
                ts, g, rr, rrd = t + ROSW_C2 * h, 2 * gs, ref_sr, ref_srd
            elif st == 2:
                for r in range(ns):
                    va[r] = z[i, r] + ROSW_A31 * K1[i, r] + ROSW_A32 * K2[i, r]
                ts, g, rr, rrd = t + ROSW_C3 * h, 2 * gs + 1, ref_sr, ref_srd
            else:
                for r in range(ns):
                    va[r] = z[i, r] + K3[i, r]
                ts, g, rr, rrd = t + h, gi + q, ref_r, ref_rd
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
            drone_rhs(law, ts, xb, cb, spb, spdb, x0b, cp[i], plant[i], gain[i], dist_amp[i],
                      dist_onset[i], ub, fx, fc, ab, ubuf)
            for k in range(3):
                LSR[i, 6 * st + k] = va[9 + k]
                LSR[i, 6 * st + 3 + k] = fx[9 + k]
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
                if do_rec:
                    for k in range(ns):
                        out_z[rec, i, k] = va[k]
                    for k in range(4):
                        out_u[rec, i, k] = ub[k]
                    for k in range(3):
                        out_sp[rec, i, k] = spb[k]
                    for k in range(nrec_aux):
                        out_aux[rec, i, k] = ab[k]
                # The stiff thrust gradient at the step's start (_rosw_gradients). xb, cb hold
                # the state still, but copying it again made the step 1.7x faster here (the
                # compiler then keeps the law's inputs apart from what it wrote).
                for k in range(12):
                    xb[k] = va[k]
                for k in range(nc):
                    cb[k] = va[12 + k]
                RA[i] = 0.0
                if call_thrust_gradient(law, t, xb, cb, spb, spdb, x0b, cp[i], ab, gx, gsp, gspd):
                    RA[i] = -gain[i] / plant[i, 0]
                    for k in range(ns):
                        RG[i, k] = gx[k]
                    for k in range(3):
                        RSP[i, k] = gsp[k]
                        RSPD[i, k] = gspd[k]
                    if ld >= 0:
                        _coupling_row(z, ld, i, RSP, RSPD, RC)
                for r in range(ns):
                    vv[r] = h * F0[i, r]
                _rosw_solve_drone(i, ld, RA, RG, RC, gh, vv, K1)
                continue
            if check_modes and AUX[i, mode_slot] != ab[mode_slot]:
                flag[i] = True
            # Stage right-hand side h F + h J S (_rosw_stage_rhs) into the stage's K, S the gamma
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
                    acc += RG[i, r] * _rosw_gamma_comb(st, K1, K2, K3, i, r)
                if ld >= 0:
                    for r in range(ns):
                        acc += RC[i, r] * _rosw_gamma_comb(st, K1, K2, K3, ld, r)
                vv[2] += h * a * acc
            # (Three call sites: choosing the array at run time made the step 1.5x slower.)
            if st == 1:
                _rosw_solve_drone(i, ld, RA, RG, RC, gh, vv, K2)
            elif st == 2:
                _rosw_solve_drone(i, ld, RA, RG, RC, gh, vv, K3)
            else:
                _rosw_solve_drone(i, ld, RA, RG, RC, gh, vv, K4)
        if ld >= 0 and flag[ld]:
            flag[i] = True
        any_flag = any_flag or flag[i]
        for r in range(ns):
            D[i, r] = z[i, r] + (ROSW_B1 * K1[i, r] + ROSW_B2 * K2[i, r]
                                 + ROSW_B3 * K3[i, r] + ROSW_B4 * K4[i, r])
    return any_flag


@njit(inline="always")
def _rosw_gamma_comb(st, K1, K2, K3, i, r):
    """Entry ``(i, r)`` of stage ``st``'s gamma combination (:func:`_comb` in the staged step)."""
    if st == 1:
        return ROSW_G21 * K1[i, r]
    if st == 2:
        return ROSW_G31 * K1[i, r] + ROSW_G32 * K2[i, r]
    return ROSW_G41 * K1[i, r] + ROSW_G42 * K2[i, r] + ROSW_G43 * K3[i, r]


# The loop's stage functions, frozen into run_kernel when it compiles. This module (cached on
# disk) takes the serial ones: a cached function that calls Numba's parallel (prange) code was
# seen to segfault when another process loaded it from the cache. hiform.simulation runs a copy
# of this module, compiled in the session and not cached, with the threaded ones when a single
# formation is split over threads (threads > 1).
_EVAL = _eval_serial
_ETD_PREDICT = _etd_predict_serial
_ETD_CORRECT = _etd_correct_serial


@njit
def _eval_sel(law, t, gi, z, sel, nsel, bounds, wv, leader, ref_id, offset, x0, cp, plant, gain,
              dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr):
    """:func:`_EVAL` on all drones (``sel`` is then ``order``), else serially on ``sel[:nsel]``
    (whole trees, leaders first)."""
    if nsel == z.shape[0]:
        _EVAL(law, t, gi, z, sel, bounds, wv, leader, ref_id, offset, x0, cp, plant, gain,
              dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr)
    else:
        _eval_range(law, t, gi, z, sel, 0, nsel, F, False, leader, ref_id, offset, x0, cp, plant,
                    gain, dist_amp, dist_onset, ref_r, ref_rd, F, U, AUX, sp, scr)


@njit
def _axpy_sel(sel, nsel, out, z, F, a):
    """``out = z + a F`` on the rows ``sel[:nsel]``."""
    for q in range(nsel):
        i = sel[q]
        for r in range(z.shape[1]):
            out[i, r] = z[i, r] + a * F[i, r]


@njit
def _rk4_steps(law, t, gq, m, stride, h, z, sel, nsel, bounds, wv, leader, ref_id, offset, x0,
               cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F0, F1, F2, F3, A, U1, AUX1,
               sp1, scr):
    """``m`` RK4 steps of size ``h`` from time ``t`` for the drones ``sel[:nsel]``, on the
    reference grid from index ``gq``, ``2 stride`` indices per step. ``F0`` holds F(t, z) on
    entry."""
    ns = z.shape[1]
    for j in range(m):
        tj = t + j * h
        g0 = gq + 2 * stride * j
        if j > 0:
            _eval_sel(law, tj, g0, z, sel, nsel, bounds, wv, leader, ref_id, offset, x0, cp,
                      plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F0, U1, AUX1, sp1, scr)
        _axpy_sel(sel, nsel, A, z, F0, 0.5 * h)
        _eval_sel(law, tj + 0.5 * h, g0 + stride, A, sel, nsel, bounds, wv, leader, ref_id,
                  offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F1, U1, AUX1,
                  sp1, scr)
        _axpy_sel(sel, nsel, A, z, F1, 0.5 * h)
        _eval_sel(law, tj + 0.5 * h, g0 + stride, A, sel, nsel, bounds, wv, leader, ref_id,
                  offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F2, U1, AUX1,
                  sp1, scr)
        _axpy_sel(sel, nsel, A, z, F2, h)
        _eval_sel(law, tj + h, g0 + 2 * stride, A, sel, nsel, bounds, wv, leader, ref_id, offset,
                  x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F3, U1, AUX1, sp1,
                  scr)
        for q in range(nsel):
            i = sel[q]
            for r in range(ns):
                z[i, r] += h / 6.0 * (F0[i, r] + 2.0 * F1[i, r] + 2.0 * F2[i, r] + F3[i, r])


@njit(nogil=True)
def run_kernel(law, method, h, substeps, mfb, mtree, n_out, record_every, z, order, bounds,
               leader, ref_id, offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, ref_sr,
               ref_srd, cls, n_modes, mode_slot, LT, E1T, E2T, out_z, out_u, out_sp, out_aux):
    """Integrate all drones over ``n_out`` output steps of ``substeps`` steps of size ``h``.

    ``z`` (N, ns) is advanced in place. Sample j of ``out_*`` holds output step
    ``j * record_every``. The linear part of drone i (ETD2) is the matrix number
    ``cls[i] * n_modes + mode``, where ``mode`` is read from ``AUX[i, mode_slot]`` (written by the
    law) when ``n_modes > 1``. ``mtree``: RK4 substeps of a ROS34PW2 step redone at a mode change,
    per drone (a power of two, the same on a whole tree); ``mfb`` their maximum (1 for the other
    methods); ``ref_r`` has ``2 mfb`` entries per step. ``bounds`` splits the
    drones into chunks run on separate threads (``[0, N]``: one thread). Returns
    ``(status, n_recorded, drone, step, component)``.
    """
    n, ns = z.shape
    na = max(out_aux.shape[2], mode_slot + 1, 1)
    q = 2 * mfb
    F0 = np.zeros((n, ns))
    F1 = np.zeros((n, ns))
    F2 = np.zeros((n, ns))
    F3 = np.zeros((n, ns))
    A = np.zeros((n, ns))
    D = np.zeros((n, ns))
    U = np.zeros((n, 4))
    U1 = np.zeros((n, 4))
    AUX = np.zeros((n, na))
    AUX1 = np.zeros((n, na))
    sp = np.zeros((n, 3))
    sp1 = np.zeros((n, 3))
    wv = np.zeros((n, 3))
    scr = make_scratch(ns, na)
    mat = np.zeros(n, dtype=np.int64)
    rosw = method == 2
    m2 = n if rosw else 0
    K1 = np.zeros((m2, ns))
    K2 = np.zeros((m2, ns))
    K3 = np.zeros((m2, ns))
    K4 = np.zeros((m2, ns))
    RA = np.zeros(m2)
    RG = np.zeros((m2, ns))
    RSP = np.zeros((m2, 3))
    RSPD = np.zeros((m2, 3))
    RC = np.zeros((m2, ns))
    check_modes = n_modes > 1
    flag = np.zeros(m2, dtype=np.bool_)
    need = np.zeros(m2, dtype=np.bool_)
    sel = np.zeros(n if rosw else 0, dtype=np.int64)
    gh = ROSW_GAMMA * h
    # On one thread ETD2 and ROS34PW2 make one pass over the drones a step (_etd2_fused,
    # _rosw_fused); split over threads they go stage by stage over all drones.
    fused = method != 1 and bounds.shape[0] <= 2
    LS = np.zeros((n if fused and method == 0 else 0, 12))
    LSR = np.zeros((n if fused and rosw else 0, 24))
    VS = np.zeros((3, ns))
    any_flag = False
    rec = 0
    for k in range(n_out + 1):
        for s in range(substeps):
            gs = k * substeps + s
            gi = gs * q
            t = gs * h
            do_rec = s == 0 and k % record_every == 0
            if fused and k < n_out and method == 0:
                _etd2_fused(law, t, gi, q, h, do_rec, rec, z, order, leader, ref_id, offset, x0,
                            cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, cls, n_modes,
                            mode_slot, LT, E1T, E2T, LS, out_z, out_u, out_sp, out_aux, scr,
                            VS)
                if do_rec:
                    rec += 1
                continue
            if fused and k < n_out:
                # ROS34PW2 in one pass: D = the new states, flag = mode changes.
                any_flag = _rosw_fused(law, t, gi, q, gs, h, do_rec, rec, z, order, leader,
                                       ref_id, offset, x0, cp, plant, gain, dist_amp, dist_onset,
                                       ref_r, ref_rd, ref_sr, ref_srd, check_modes, mode_slot, F0,
                                       U, AUX, sp, K1, K2, K3, K4, RA, RG, RSP, RSPD, RC, LSR, D,
                                       flag, out_z, out_u, out_sp, out_aux, scr, VS)
                if do_rec:
                    rec += 1
            else:
                _EVAL(law, t, gi, z, order, bounds, wv, leader, ref_id, offset, x0, cp, plant,
                      gain, dist_amp, dist_onset, ref_r, ref_rd, F0, U, AUX, sp, scr)
                if do_rec:
                    _record(rec, z, U, sp, AUX, out_z, out_u, out_sp, out_aux)
                    rec += 1
                if k == n_out:
                    break
                if method == 0:
                    _ETD_PREDICT(bounds, z, F0, A, cls, n_modes, mode_slot, AUX, mat, E1T, scr[13])
                    _EVAL(law, t + h, gi + q, A, order, bounds, wv, leader, ref_id, offset, x0,
                          cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F1, U1, AUX1, sp1,
                          scr)
                    _ETD_CORRECT(bounds, z, F0, F1, A, D, mat, LT, E2T, scr[13])
                    continue
                if method == 1:
                    # RK4; the reference grid has every half step.
                    _rk4_steps(law, t, gi, 1, 1, h, z, order, n, bounds, wv, leader, ref_id,
                               offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd,
                               F0, F1, F2, F3, A, U1, AUX1, sp1, scr)
                    continue
                # ROS34PW2 with the stiff thrust gradient (module docstring), stage by stage.
                _rosw_gradients(law, t, gi, z, order, leader, ref_id, x0, cp, plant, gain,
                                ref_rd, F0, AUX, sp, RA, RG, RSP, RSPD, RC, scr)
                _comb(D, 1, h, F0, 0.0, F0, 0.0, F0)
                _rosw_solve(order, leader, z, RA, RG, RC, gh, D, K1)
                for r in range(flag.shape[0]):
                    flag[r] = False
                # Stage 2.
                _axpy(0, n, A, z, K1, ROSW_A21)
                _EVAL(law, t + ROSW_C2 * h, 2 * gs, A, order, bounds, wv, leader, ref_id,
                      offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_sr, ref_srd, F1, U1,
                      AUX1, sp1, scr)
                if check_modes:
                    _flag_mode_changes(AUX, AUX1, mode_slot, flag)
                _comb(F2, 1, ROSW_G21, K1, 0.0, K1, 0.0, K1)
                _rosw_stage_rhs(order, leader, z, RA, RG, RC, h, F1, F2, D)
                _rosw_solve(order, leader, z, RA, RG, RC, gh, D, K2)
                # Stage 3.
                _lincomb(A, z, ROSW_A31, K1, ROSW_A32, K2)
                _EVAL(law, t + ROSW_C3 * h, 2 * gs + 1, A, order, bounds, wv, leader, ref_id,
                      offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_sr, ref_srd, F1, U1,
                      AUX1, sp1, scr)
                if check_modes:
                    _flag_mode_changes(AUX, AUX1, mode_slot, flag)
                _comb(F2, 2, ROSW_G31, K1, ROSW_G32, K2, 0.0, K2)
                _rosw_stage_rhs(order, leader, z, RA, RG, RC, h, F1, F2, D)
                _rosw_solve(order, leader, z, RA, RG, RC, gh, D, K3)
                # Stage 4 (alpha_4 = (0, 0, 1)).
                _axpy(0, n, A, z, K3, 1.0)
                _EVAL(law, t + h, gi + q, A, order, bounds, wv, leader, ref_id, offset, x0,
                      cp, plant, gain, dist_amp, dist_onset, ref_r, ref_rd, F1, U1, AUX1, sp1,
                      scr)
                if check_modes:
                    _flag_mode_changes(AUX, AUX1, mode_slot, flag)
                _comb(F2, 3, ROSW_G41, K1, ROSW_G42, K2, ROSW_G43, K3)
                _rosw_stage_rhs(order, leader, z, RA, RG, RC, h, F1, F2, D)
                _rosw_solve(order, leader, z, RA, RG, RC, gh, D, K4)
                any_flag = False
                for j in range(n):
                    i = order[j]
                    ld = leader[i]
                    if ld >= 0 and flag[ld]:
                        flag[i] = True
                    any_flag = any_flag or flag[i]
                    for r in range(ns):
                        D[i, r] = z[i, r] + (ROSW_B1 * K1[i, r] + ROSW_B2 * K2[i, r]
                                             + ROSW_B3 * K3[i, r] + ROSW_B4 * K4[i, r])
            # A law changed mode within the step (a kink of the right-hand side): that drone
            # and its followers redo the step with RK4 (mtree[drone] substeps, a power of two
            # dividing mfb); their leaders are integrated alongside for the setpoints only
            # and keep their ROS34PW2 step. No other drone is touched, so a drone's flight
            # does not depend on drones that are not its leaders.
            if any_flag:
                for i in range(n):
                    need[i] = flag[i]
                for j in range(n - 1, -1, -1):
                    i = order[j]
                    if need[i] and leader[i] >= 0:
                        need[leader[i]] = True
            m = mfb
            while any_flag and m >= 1:
                nsel = 0
                for j in range(n):
                    i = order[j]
                    if need[i] and mtree[i] == m:
                        sel[nsel] = i
                        nsel += 1
                if nsel > 0:
                    _rk4_steps(law, t, gi, m, mfb // m, h / m, z, sel, nsel, bounds, wv, leader,
                               ref_id, offset, x0, cp, plant, gain, dist_amp, dist_onset, ref_r,
                               ref_rd, F0, F1, F2, F3, A, U1, AUX1, sp1, scr)
                m //= 2
            for i in range(n):
                if not need[i] or not flag[i]:
                    for r in range(ns):
                        z[i, r] = D[i, r]
                need[i] = False
        if k == n_out:
            break
        status, drone, comp = _check(z)
        if status != STATUS_OK:
            return status, rec, drone, k + 1, comp
    return STATUS_OK, rec, -1, n_out, -1
