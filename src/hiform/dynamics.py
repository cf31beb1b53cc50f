"""The 12-state nonlinear quadcopter model of the paper (Eqs. 1-6), its mixers and linearisation.

State (Eq. 7), with the index constants of this module::

    x = [vx vy vz wx wy wz theta phi psi X Y Z]
         VX VY VZ WX WY WZ THETA PHI PSI X  Y  Z

``vx, vy, vz`` are body-frame velocities [m/s], ``wx, wy, wz`` body rates [rad/s],
``theta, phi, psi`` pitch, roll and yaw [rad], ``X, Y, Z`` the world position [m] with Z up.
Input (Eq. 8): ``u = [T Mx My Mz]`` (total thrust [N], body torques [N m]).

Frames, as in the paper: the body frame has z pointing down (thrust T > 0 lifts the drone) and
the world position obeys Eq. 5, which is the NED rotation with its third row negated, so the
world frame (x, y, z up) is *left-handed*. Positive pitch accelerates towards -x, positive roll
towards +y. Plots in 3-D flip the y axis label accordingly (see :mod:`hiform.report`).

Every function here is batched over leading axes: ``f(x)[b] == f(x[b])``.
"""

from __future__ import annotations

import math

import numpy as np

from hiform._jit import njit
from hiform.errors import ConfigError
from hiform.params import QuadParams

__all__ = [
    "VX", "VY", "VZ", "WX", "WY", "WZ", "THETA", "PHI", "PSI", "X", "Y", "Z",
    "POS", "STATE_NAMES", "INPUT_NAMES", "N_STATES", "N_INPUTS",
    "derivatives", "world_velocity", "mixer_matrix", "mix", "unmix",
    "linearize", "controllability_rank", "params_array",
]

VX, VY, VZ, WX, WY, WZ, THETA, PHI, PSI, X, Y, Z = range(12)
POS = slice(X, Z + 1)
N_STATES = 12
N_INPUTS = 4
STATE_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz", "theta", "phi", "psi", "X", "Y", "Z")
INPUT_NAMES = ("T", "Mx", "My", "Mz")

# Index constants of the plain parameter vector the kernels take (QuadParams.as_array()).
P_MASS, P_G, P_JX, P_JY, P_JZ, P_JMP, P_KWT, P_KMT = range(8)
N_PARAMS = 8


@njit(inline="always")
def world_velocity_from_trig(vx, vy, vz, ct, st, cph, sph, cs, ss):
    """World-frame velocity ``(Xdot, Ydot, Zdot)`` of Eq. 5 from the body velocity ``vx, vy, vz``
    [m/s] and the cosines and sines of theta (``ct, st``), phi (``cph, sph``) and psi (``cs, ss``),
    for laws and kernels that have those already; the same operations in the same order as
    :func:`world_velocity_into`, so the results are bit-identical."""
    return (vx * cs * ct + vy * (-ss * cph + cs * st * sph) + vz * (ss * sph + cs * st * cph),
            vx * ss * ct + vy * (cs * cph + ss * st * sph) + vz * (-cs * sph + ss * st * cph),
            vx * st - vy * ct * sph - vz * ct * cph)


@njit(inline="always")
def world_velocity_into(x, out):
    """World-frame velocity [Xdot, Ydot, Zdot] of one drone (Eq. 5), written into ``out`` (3,)."""
    th, ph, ps = x[THETA], x[PHI], x[PSI]
    out[0], out[1], out[2] = world_velocity_from_trig(x[VX], x[VY], x[VZ], math.cos(th), math.sin(th),
                                                      math.cos(ph), math.sin(ph), math.cos(ps),
                                                      math.sin(ps))


@njit(inline="always")
def derivatives_into(x, u, p, out):
    """Time derivative of one drone's state (Eqs. 1, 2, 5, 6), written into ``out`` (12,).

    ``x`` (12,), ``u`` (4,) ``[T Mx My Mz]`` (the thrust and torques the plant receives), ``p`` the
    parameter vector of :meth:`QuadParams.as_array`.
    """
    m, g, jx, jy, jz, jmp, kwt, kmt = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    vx, vy, vz = x[VX], x[VY], x[VZ]
    wx, wy, wz = x[WX], x[WY], x[WZ]
    th, ph = x[THETA], x[PHI]
    thrust, mx, my, mz = u[0], u[1], u[2], u[3]
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(ph), math.sin(ph)
    # Eq. 1: translational accelerations in the body frame (z down).
    out[VX] = -vz * wy + vy * wz - g * st
    out[VY] = -vx * wz + vz * wx + g * ct * sp
    out[VZ] = -vy * wx + vx * wy + g * ct * cp - thrust / m
    # Eq. 2 (general Jx != Jy form of the last line; the gyroscopic term as printed).
    gyro = kwt / kmt * jmp * mz
    out[WX] = (-wy * wz * (jz - jy) + mx - gyro * wy) / jx
    out[WY] = (-wx * wz * (jx - jz) + my - gyro * wx) / jy
    out[WZ] = (-wx * wy * (jy - jx) + mz) / jz
    # Eq. 6: Euler angle rates.
    tt = st / ct
    out[THETA] = wy * cp - wz * sp
    out[PHI] = wx + wy * sp * tt + wz * cp * tt
    out[PSI] = (wy * sp + wz * cp) / ct
    # Eq. 5: world position rates, reusing the angles' sines and cosines.
    out[X], out[Y], out[Z] = world_velocity_from_trig(vx, vy, vz, ct, st, cp, sp, math.cos(x[PSI]),
                                                      math.sin(x[PSI]))


@njit
def _derivatives_rows(xs, us, ps, out):
    for i in range(xs.shape[0]):
        derivatives_into(xs[i], us[i], ps[i], out[i])


@njit
def _world_velocity_rows(xs, out):
    for i in range(xs.shape[0]):
        world_velocity_into(xs[i], out[i])


def params_array(params: QuadParams | np.ndarray) -> np.ndarray:
    """Plain parameter vector(s) ``(..., 8)`` from a :class:`QuadParams` or an array."""
    if isinstance(params, QuadParams):
        return params.as_array()
    arr = np.asarray(params, dtype=np.float64)
    if arr.shape[-1:] != (N_PARAMS,):
        raise ConfigError(f"parameter array must have a last axis of {N_PARAMS}, got shape {arr.shape}")
    return arr


def derivatives(x: np.ndarray, u: np.ndarray, params: QuadParams | np.ndarray) -> np.ndarray:
    r"""State derivative of the nonlinear model, Eqs. 1-6, batched over leading axes.

    Parameters
    ----------
    x : array_like, shape (..., 12)
        States in Eq. 7 order.
    u : array_like, shape (..., 4)
        Inputs ``[T, Mx, My, Mz]`` [N, N m].
    params : QuadParams or array_like, shape (..., 8)
        Parameters; an array broadcasts against the batch (per-drone masses, for instance).

    Returns
    -------
    ndarray, shape (..., 12)
        :math:`\dot x`.

    Notes
    -----
    .. math::

        \dot v_z = -v_y w_x + v_x w_y + g\cos\theta\cos\phi - T/m \quad (1)

    and likewise for the other components (Eqs. 1, 2, 5, 6 of [1]_). Eq. 2's last line is
    used in its general form :math:`\dot w_z = (M_z - (J_y - J_x) w_x w_y)/J_z`, which reduces to
    the printed :math:`M_z/J_z` for :math:`J_x = J_y`.

    References
    ----------
    .. [1] "Comparison of Linear and Nonlinear Methods for Distributed Control of a Hierarchical
       Formation of UAVs".

    Examples
    --------
    >>> import numpy as np
    >>> from hiform.params import PAPER_PARAMS as p
    >>> xdot = derivatives(np.zeros(12), [p.mass * p.g, 0, 0, 0], p)
    >>> float(np.abs(xdot).max())
    0.0
    """
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    p = params_array(params)
    if x.shape[-1:] != (N_STATES,) or u.shape[-1:] != (N_INPUTS,):
        raise ConfigError(f"x must end in 12 and u in 4 components, got {x.shape} and {u.shape}")
    batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1], p.shape[:-1])
    xs = np.ascontiguousarray(np.broadcast_to(x, batch + (N_STATES,)).reshape(-1, N_STATES))
    us = np.ascontiguousarray(np.broadcast_to(u, batch + (N_INPUTS,)).reshape(-1, N_INPUTS))
    ps = np.ascontiguousarray(np.broadcast_to(p, batch + (N_PARAMS,)).reshape(-1, N_PARAMS))
    out = np.empty_like(xs)
    _derivatives_rows(xs, us, ps, out)
    return out.reshape(batch + (N_STATES,))


def world_velocity(x: np.ndarray) -> np.ndarray:
    """World-frame velocity ``[Xdot, Ydot, Zdot]`` (Eq. 5), shape (..., 3), for states (..., 12)."""
    x = np.asarray(x, dtype=np.float64)
    xs = np.ascontiguousarray(x.reshape(-1, N_STATES))
    out = np.empty((xs.shape[0], 3))
    _world_velocity_rows(xs, out)
    return out.reshape(x.shape[:-1] + (3,))


def mixer_matrix(params: QuadParams, configuration: str = "plus") -> np.ndarray:
    """Matrix mapping the four rotor thrusts to ``[T, Mx, My, Mz]``: Eq. 3 (plus) or Eq. 4 (cross)."""
    l, k = params.arm_m, params.k_MT
    if configuration == "plus":
        return np.array([[1.0, 1.0, 1.0, 1.0],
                         [0.0, -l, 0.0, l],
                         [l, 0.0, -l, 0.0],
                         [k, -k, k, -k]])
    if configuration == "cross":
        a = math.sqrt(2.0) / 2.0 * l
        return np.array([[1.0, 1.0, 1.0, 1.0],
                         [a, -a, -a, a],
                         [a, a, -a, -a],
                         [k, -k, k, -k]])
    raise ConfigError(f"unknown mixer configuration {configuration!r}; valid: 'plus', 'cross'")


def mix(rotor_thrusts_N: np.ndarray, params: QuadParams, configuration: str = "plus") -> np.ndarray:
    """``[T, Mx, My, Mz]`` from rotor thrusts ``(..., 4)`` [N] (Eq. 3 or 4)."""
    return np.asarray(rotor_thrusts_N, dtype=np.float64) @ mixer_matrix(params, configuration).T


def unmix(u: np.ndarray, params: QuadParams, configuration: str = "plus") -> np.ndarray:
    """Rotor thrusts ``(..., 4)`` [N] that produce ``u = [T, Mx, My, Mz]`` (inverse of Eq. 3 or 4)."""
    inv = np.linalg.inv(mixer_matrix(params, configuration))
    return np.asarray(u, dtype=np.float64) @ inv.T


def linearize(params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    r"""The linear model of Eqs. 14-15 at hover (:math:`x = 0`, :math:`T = mg`).

    Returns
    -------
    A : ndarray, shape (12, 12)
    B : ndarray, shape (12, 4)
        :math:`\dot{\delta x} = A\,\delta x + B\,\delta u` with
        :math:`\delta u = u - [mg, 0, 0, 0]`.

    Notes
    -----
    Eq. 14: :math:`\dot x = [-g\theta,\ g\phi,\ -T/m,\ M_x/J_x,\ M_y/J_y,\ M_z/J_z,\ w_y,\ w_x,\
    w_z,\ v_x,\ v_y,\ -v_z]^T`. Tests check it against finite differences of :func:`derivatives`.
    """
    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, N_INPUTS))
    A[VX, THETA] = -params.g
    A[VY, PHI] = params.g
    A[THETA, WY] = 1.0
    A[PHI, WX] = 1.0
    A[PSI, WZ] = 1.0
    A[X, VX] = 1.0
    A[Y, VY] = 1.0
    A[Z, VZ] = -1.0
    B[VZ, 0] = -1.0 / params.mass
    B[WX, 1] = 1.0 / params.Jx
    B[WY, 2] = 1.0 / params.Jy
    B[WZ, 3] = 1.0 / params.Jz
    return A, B


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the controllability matrix ``[B, AB, ..., A^(n-1) B]`` (python-control's ``ctrb``)."""
    import control

    return int(np.linalg.matrix_rank(control.ctrb(A, B)))
