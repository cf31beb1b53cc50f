"""An independent reference for the quadcopter model and both laws, in plain NumPy.

Written from the paper's equations (Eqs. 1-6, 18-23, 31, Appendix A/B, Tables 1, 3, 9) in a
formulation that differs on purpose from hiform's scalar, expanded expressions:

* attitude: the rotation matrix is the product of elementary rotations ``Rz(psi) Ry(theta)
  Rx(phi)`` (the NED z-y-x convention) with its third row negated, which is the paper's Eq. 5
  (world z up, a left-handed world frame);
* translation (Eq. 1) in Newton-Euler vector form ``m v' = -w x (m v) + R^T (m g_w) - T e_z``
  with the world gravity ``g_w = (0, 0, -g)`` pulled back through the paper's rotation, and the
  thrust along -z of the body (body z points down);
* rotation (Eq. 2) as Euler's equation ``J w' = -w x (J w) + M - h [w_y, w_x, 0]`` with
  ``h = k_wT / k_MT J_mp M_z`` (the gyroscopic term as printed);
* Euler-angle rates (Eq. 6) by *solving* ``w = E(phi, theta) [phi', theta', psi']``, where the
  columns of ``E`` are the body components of the three elementary rotation axes, built from the
  elementary matrices, instead of the closed-form inverse;
* the laws evaluate the equations with vectors and small matrices; only the designed LQR gain
  matrices and the SMC-PD tuning numbers are taken from hiform's controller objects (attributes,
  never its compiled laws, kernels or dynamics functions).

Nothing here imports hiform's dynamics, engine or law functions.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

# ---------------------------------------------------------------- the paper's numbers, transcribed
TABLE1 = dict(g=9.81, arm_m=0.2, mass=0.8, J_mp=0.0, Jx=1.8e-3, Jy=1.8e-3, Jz=1.5e-3, k_MT=0.1)
STEP_TARGET_M = np.array([2.0, 4.0, 10.0])  # Table 3, step at t = 0
TABLE9 = {  # level: (x_P, x_D, y_P, y_D, z_P, z_D, x_lead, y_lead)
    1: (-0.155, -0.2, 0.06, 0.127, 3.085, 0.66, False, False),
    2: (-0.11, -0.376, 0.14, 0.176, 10.3, 2.1, False, True),
    3: (-0.1, -0.12, 0.2, 0.25, 15.0, 5.0, True, True),
    4: (-0.3, -0.25, 0.2, 0.3, 17.0, 5.0, True, True),
}
LEAD_ZERO, LEAD_POLE = 0.01, 1.0  # Table 9: (s + 0.01) / (s + 1)
APPENDIX_A_BETA = (0.1, 0.1, 0.1, 0.1)
APPENDIX_A_C = (0.25, 4.0, 8.0, 0.5)  # hiform recalibrates c_T (13.72), the other three as printed
APPENDIX_B_TAU_S = 0.57  # G_zr = 1 / (0.57 s + 1)
APPENDIX_B_Q = np.array([3, 4.5, 6000, 1080, 1080, 1080, 180, 180, 180, 0.5, 0.75, 1000,
                         15, 22.5, 30000], dtype=float)
APPENDIX_B_R = np.ones(4)

E_X, E_Y, E_Z = np.eye(3)


# ---------------------------------------------------------------- kinematics
def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation(theta, phi, psi):
    """Body -> world velocity map of Eq. 5: the NED rotation Rz Ry Rx, third row negated."""
    R = rot_z(psi) @ rot_y(theta) @ rot_x(phi)
    return np.diag([1.0, 1.0, -1.0]) @ R


def euler_rate_matrix(theta, phi):
    """``E`` with ``w = E [phi', theta', psi']``: roll rate about body x, pitch rate about the
    once-rolled y axis, yaw rate about the twice-rotated z axis (body components)."""
    Rx_t = rot_x(phi).T
    Ry_t = rot_y(theta).T
    return np.column_stack([E_X, Rx_t @ E_Y, Rx_t @ Ry_t @ E_Z])


def euler_rates(theta, phi, w):
    """``(theta', phi', psi')`` (Eq. 6) from the body rates ``w``, by solving ``E q' = w``."""
    phid, thd, psd = np.linalg.solve(euler_rate_matrix(theta, phi), w)
    return thd, phid, psd


def world_velocity(x):
    return rotation(x[6], x[7], x[8]) @ x[0:3]


# ---------------------------------------------------------------- the plant (Eqs. 1, 2, 5, 6)
def plant_derivative(x, u, p):
    """``x'`` of one drone; ``p = (m, g, Jx, Jy, Jz, J_mp, k_wT, k_MT)``; ``u = (T, Mx, My, Mz)``."""
    m, g, jx, jy, jz, jmp, kwt, kmt = p
    v, w = x[0:3], x[3:6]
    theta, phi, psi = x[6], x[7], x[8]
    R = rotation(theta, phi, psi)
    J = np.diag([jx, jy, jz])
    thrust, M = u[0], np.asarray(u[1:4], dtype=float)
    gravity_world = np.array([0.0, 0.0, -m * g])  # world z up
    vdot = (-np.cross(w, m * v) + R.T @ gravity_world - thrust * E_Z) / m
    h = kwt / kmt * jmp * M[2]
    wdot = np.linalg.solve(J, -np.cross(w, J @ w) + M - h * np.array([w[1], w[0], 0.0]))
    thd, phid, psd = euler_rates(theta, phi, w)
    pdot = R @ v
    return np.concatenate([vdot, wdot, [thd, phid, psd], pdot])


# ---------------------------------------------------------------- first-order LTI blocks
def lead_ss(zero=LEAD_ZERO, pole=LEAD_POLE):
    """(A, B, C, D) of (s + zero)/(s + pole) = 1 + (zero - pole)/(s + pole)."""
    return -pole, 1.0, zero - pole, 1.0


def prefilter_ss(tau):
    """(A, B, C, D) of 1/(tau s + 1) = (1/tau)/(s + 1/tau)."""
    return -1.0 / tau, 1.0, 1.0 / tau, 0.0


# ---------------------------------------------------------------- LQR-I (Eq. 31, Appendix B)
def lqr_design(params=TABLE1, q=APPENDIX_B_Q, r=APPENDIX_B_R):
    """``(Kp, Ki)`` from the Riccati equation of the hover linearisation (Eq. 14) augmented with
    ``xi' = r - p``; cost ``x_a^T Q x_a + u^T R u`` with ``x_a = [x, integral of p]``."""
    m, g = params["mass"], params["g"]
    A = np.zeros((15, 15))
    B = np.zeros((15, 4))
    A[0, 6], A[1, 7] = -g, g  # vx' = -g theta, vy' = g phi
    A[6, 4], A[7, 3], A[8, 5] = 1.0, 1.0, 1.0  # theta' = wy, phi' = wx, psi' = wz
    A[9, 0], A[10, 1], A[11, 2] = 1.0, 1.0, -1.0  # X' = vx, Y' = vy, Z' = -vz
    A[12:15, 9:12] = np.eye(3)  # augmented: integral of the position
    B[2, 0] = -1.0 / m
    B[3, 1], B[4, 2], B[5, 3] = 1.0 / params["Jx"], 1.0 / params["Jy"], 1.0 / params["Jz"]
    Rm = np.diag(r)
    P = scipy.linalg.solve_continuous_are(A, B, np.diag(q), Rm)
    K = np.linalg.solve(Rm, B.T @ P)
    # u = -K [x; int p] and int p = -xi (+ const): u = -Kp x + Kz xi.
    return K[:, :12], K[:, 12:]


class LqrReference:
    """LQR-I law: ``u = Ki xi - Kp (x - x0)``, ``xi' = [r_x, r_y, G_zr r_z] - p``; memory
    ``c = [xi_x, xi_y, xi_z, q]`` with ``q`` the root's prefilter state (zero for followers)."""

    def __init__(self, Kp, Ki, tau=APPENDIX_B_TAU_S):
        self.Kp, self.Ki = np.asarray(Kp, float), np.asarray(Ki, float)
        self.pf = prefilter_ss(tau)

    def initial_memory(self, z0_m, is_root):
        a, b, c, d = self.pf
        return np.array([0.0, 0.0, 0.0, z0_m / c if is_root else 0.0])

    def law(self, x, cmem, sp, spdot, x0_pos, is_root):
        a, b, c, d = self.pf
        r = np.array(sp, dtype=float)
        qdot = 0.0
        if is_root:
            r[2] = c * cmem[3] + d * sp[2]
            qdot = a * cmem[3] + b * sp[2]
        dev = np.array(x, dtype=float)
        dev[9:12] -= x0_pos
        u = self.Ki @ cmem[0:3] - self.Kp @ dev
        return u, np.concatenate([r - x[9:12], [qdot]])


# ---------------------------------------------------------------- SMC-PD (Eqs. 18-23, default reading)
def sat(v):
    return np.clip(v, -1.0, 1.0)


class SmcReference:
    """SMC-PD in hiform's default reading: thrust surface ``s_T = z' - PD_z`` ("rate"), the
    equivalent thrust divided by ``cos(theta) cos(phi)`` throughout ("consistent"), the lead
    compensator in series after the x/y PD ("series"), derivative terms on the error ("error"),
    Eq. 22's clipped saturation ("clip"). Memory ``c = [q_lead_x, q_lead_y]``.

    ``pd`` per drone: (x_P, x_D, y_P, y_D, z_P, z_D, x_lead, y_lead); ``c``, ``beta``, ``k`` the
    surface slopes, boundary layers and switching-gain factors of (T, Mx, My, Mz); ``model`` the
    design model (m, g, Jx, Jy, Jz) used by the equivalent control.
    """

    def __init__(self, c, beta, k, model, lead=(LEAD_ZERO, LEAD_POLE)):
        self.c = np.asarray(c, float)
        self.beta = np.asarray(beta, float)
        self.k = np.asarray(k, float)
        self.model = tuple(float(v) for v in model)
        self.lead = lead_ss(*lead)

    def _outer(self, e, edot, kp, kd, lead_on, q):
        w = kp * e + kd * edot  # Eq. 18's PD
        if not lead_on:
            return w, 0.0
        a, b, c, d = self.lead
        return c * q + d * w, a * q + b * w  # Eq. 19 in series

    def law(self, x, cmem, sp, spdot, pd):
        m, g, jx, jy, jz = self.model
        xp, xd, yp, yd, zp, zd, xl, yl = pd
        theta, phi, psi = x[6], x[7], x[8]
        v, w = x[0:3], x[3:6]
        pdot = world_velocity(x)
        e = np.asarray(sp, float) - x[9:12]
        edot = np.asarray(spdot, float) - pdot
        theta_ref, q1 = self._outer(e[0], edot[0], xp, xd, xl, cmem[0])
        phi_ref, q2 = self._outer(e[1], edot[1], yp, yd, yl, cmem[1])
        pd_z = zp * e[2] + zd * edot[2]
        thd, phid, psd = euler_rates(theta, phi, w)
        cc = np.cos(theta) * np.cos(phi)
        J = np.array([jx, jy, jz])
        # Surfaces (Eq. 20), errors measured minus reference; yaw reference 0.
        s = np.array([pdot[2] - pd_z,
                      self.c[1] * (phi - phi_ref) + phid,
                      self.c[2] * (theta - theta_ref) + thd,
                      self.c[3] * psi + psd])
        # Appendix A's lower bounds of K_alpha, times the factors.
        bounds = np.array([m / cc, jx, jy / np.cos(phi), jz * np.cos(theta) / np.cos(phi)])
        gyro = -np.cross(w, J * w)  # -w x (J w) of Eq. 2: [-(Jz-Jy) wy wz, -(Jx-Jz) wx wz, ...]
        # Equivalent controls (Eq. 23; thrust with the consistent 1/(cos cos) on all terms).
        accel_z_body = -v[1] * w[0] + v[0] * w[1] + g * cc
        uhat = np.array([
            m * (-self.c[0] * pdot[2] + accel_z_body) / cc,
            -self.c[1] * jx * phid - gyro[0],
            -self.c[2] * jy * thd / np.cos(phi) - gyro[1],
            -self.c[3] * jz * (w[1] * np.tan(phi) + w[2]),
        ])
        u = uhat - self.k * bounds * sat(s / self.beta)  # Eqs. 21-22
        return u, np.array([q1, q2]), s


def smc_from_controller(ctrl):
    """:class:`SmcReference` with the tuning numbers read from an ``SmcPd`` object's attributes."""
    m = ctrl.model
    return SmcReference(ctrl.c, ctrl.beta, ctrl.k_factors, (m.mass, m.g, m.Jx, m.Jy, m.Jz),
                        (ctrl.lead_zero, ctrl.lead_pole))


def smc_pd_row(ctrl, level):
    gl = ctrl.gains_for_level(int(level))
    return tuple(gl[k] for k in ("x_P", "x_D", "y_P", "y_D", "z_P", "z_D", "x_lead", "y_lead"))


# ---------------------------------------------------------------- closed loop of a formation
class ClosedLoop:
    """Independent closed-loop right-hand side of a formation flying the paper's step (Table 3).

    ``leader[i]`` (-1 for the root), ``offset`` (N, 3), ``x0_pos`` (N, 3), ``plant`` (N, 8) rows
    ``(m, g, Jx, Jy, Jz, J_mp, k_wT, k_MT)``; ``kind`` "lqr" (``ref`` an :class:`LqrReference`)
    or "smc" (``ref`` an :class:`SmcReference`, ``pd`` a row per drone). Drones are evaluated in
    an order where every leader comes before its followers.
    """

    def __init__(self, kind, ref, leader, offset, x0_pos, plant, pd=None, target=STEP_TARGET_M):
        self.kind, self.ref = kind, ref
        self.leader = np.asarray(leader, int)
        self.offset = np.asarray(offset, float)
        self.x0_pos = np.asarray(x0_pos, float)
        self.plant = np.asarray(plant, float)
        self.pd = pd
        self.target = np.asarray(target, float)
        self.n = len(self.leader)
        self.nc = 4 if kind == "lqr" else 2
        self.ns = 12 + self.nc
        order, seen = [], set()
        while len(order) < self.n:
            for i in range(self.n):
                if i not in seen and (self.leader[i] < 0 or self.leader[i] in seen):
                    order.append(i)
                    seen.add(i)
        self.order = order

    def initial_state(self):
        z = np.zeros((self.n, self.ns))
        z[:, 9:12] = self.x0_pos
        if self.kind == "lqr":
            for i in range(self.n):
                z[i, 12:] = self.ref.initial_memory(self.x0_pos[i, 2], self.leader[i] < 0)
        return z.ravel()

    def setpoint(self, t, z, i):
        ld = self.leader[i]
        if ld < 0:
            return (self.target.copy() if t >= 0.0 else np.zeros(3)), np.zeros(3)
        return z[ld, 9:12] + self.offset[i], world_velocity(z[ld, :12])

    def drone(self, t, z, i):
        """``(x', c', u)`` of drone ``i`` in the formation state ``z`` (N, ns)."""
        x, c = z[i, :12], z[i, 12:]
        sp, spd = self.setpoint(t, z, i)
        if self.kind == "lqr":
            u, cdot = self.ref.law(x, c, sp, spd, self.x0_pos[i], self.leader[i] < 0)
        else:
            u, cdot, _ = self.ref.law(x, c, sp, spd, self.pd[i])
        return plant_derivative(x, u, self.plant[i]), cdot, u

    def rhs(self, t, zflat):
        z = np.asarray(zflat, float).reshape(self.n, self.ns)
        out = np.empty_like(z)
        for i in self.order:
            fx, fc, _ = self.drone(t, z, i)
            out[i, :12], out[i, 12:] = fx, fc
        return out.ravel()
