"""A user-defined controller: a cascaded PD on position and attitude, with a hover trim.

It follows the protocol of :mod:`hiform.control.base`: ``law(t, x, c, sp, spdot, x0, cp, u, cdot,
aux)`` writes the input ``u = [T, Mx, My, Mz]``; it has no controller memory. It reads the state by
the index names of :mod:`hiform.dynamics` (``x[X]``, ``x[VX]``, ... in Eq. 7 order). Decorated with
``numba.njit`` it is compiled into the simulation kernel; undecorated it runs on the slower
pure-Python path with identical results.

Run it:  hiform examples --copy examples && python examples/custom_pd.py
Or put it through the paper's study beside SMC-PD and LQR-I (README, "Compare your controller"):
         hiform compare --controller lqr-i --controller smc-pd --controller examples/custom_pd.py:make_controller
"""

import math

import numba
import numpy as np

from hiform import simulate
from hiform.control.base import FunctionController
from hiform.dynamics import PHI, PSI, THETA, VX, VY, VZ, WX, WY, WZ, X, Y, Z

# cp = [mass, g, kp_xy, kd_xy, kp_z, kd_z, kp_att, kd_att, Jx, Jy, Jz]
PD_PARAMS = [0.8, 9.81, 0.3, 0.6, 4.0, 3.0, 100.0, 20.0, 1.8e-3, 1.8e-3, 1.5e-3]


def pd_law(t, x, c, sp, spdot, x0, cp, u, cdot, aux):
    m, g, kp, kd, kpz, kdz, ka, kda, jx, jy, jz = (cp[0], cp[1], cp[2], cp[3], cp[4], cp[5],
                                                   cp[6], cp[7], cp[8], cp[9], cp[10])
    th, ph = x[THETA], x[PHI]
    # World velocity for a small tilt (Eq. 5 at psi = 0): Xdot ~ vx, Ydot ~ vy, Zdot ~ -vz.
    ax = kp * (sp[0] - x[X]) + kd * (spdot[0] - x[VX])
    ay = kp * (sp[1] - x[Y]) + kd * (spdot[1] - x[VY])
    az = kpz * (sp[2] - x[Z]) + kdz * (spdot[2] + x[VZ])
    theta_ref = -ax / g  # positive pitch accelerates towards -x
    phi_ref = ay / g     # positive roll accelerates towards +y
    u[0] = m * (g + az) / (math.cos(th) * math.cos(ph))
    u[1] = jx * (ka * (phi_ref - ph) - kda * x[WX])
    u[2] = jy * (ka * (theta_ref - th) - kda * x[WY])
    u[3] = jz * (-ka * x[PSI] - kda * x[WZ])


pd_law_compiled = numba.njit(pd_law)


def make_controller(compiled: bool = True) -> FunctionController:
    """The PD controller as a hiform controller (compiled or pure Python)."""
    return FunctionController(law=pd_law_compiled if compiled else pd_law, params=PD_PARAMS,
                              n_ctrl_states=0, name="custom-pd")


if __name__ == "__main__":
    res = simulate(controller=make_controller(), reference="step", duration_s=25.0)
    err = np.linalg.norm(res.pos_w[-1] - res.setpoint[-1], axis=1)
    print(f"{res.status.value}: worst final distance from setpoint {err.max():.3f} m")
