r"""The cost ``hiform compare`` ranks controllers by: tracking error and input deviation from hover.

The paper's Table 8 cost (:func:`hiform.metrics.control_cost`, kept under that name in the
reproduction) integrates the *absolute* state and input: :math:`x^T Q_x x` with the drones at
Z = 10 m and :math:`u^T R u` with the hover thrust. Both terms are there for any controller that
holds the formation at its setpoint, so they measure where the formation flies, not how well it
follows: on the paper's step the leader's from-x term, almost all of it :math:`Q_Z Z^2` at 10 m,
is 2.55e6 of its Table 8 total of 3.92e6, and a controller that climbs later pays less of it. A
ranking needs a cost that is zero for perfect tracking at hover:

.. math::

    J = \sum_i \int \left[ e_i^T Q_e e_i + (u_i - u_{h,i})^T R (u_i - u_{h,i}) \right] dt,

with :math:`e_i = r_i - p_i` the drone's distance from its setpoint as commanded (the
formation's setpoint, the same for every controller: not a controller's own prefiltered
reference), :math:`u_{h,i} = (m_i g, 0, 0, 0)` the input that holds drone :math:`i` (its plant
mass) at hover, and the paper's own weights: :math:`Q_e = \mathrm{diag}(q_{13..15})` = diag(15,
22.5, 30000), the weights Appendix B puts on the position errors' integrals and Table 8 on the
errors, and :math:`R = I` (Appendix B). Integrals use the trapezoid rule over the samples; a
failed drone counts until it fails (:meth:`hiform.result.SimResult.live_mask`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TRACKING_Q_E", "TRACKING_R", "tracking_cost"]


def _weights():
    from hiform.control.lqr_integral import APPENDIX_B_Q_DIAG, APPENDIX_B_R_DIAG

    return np.asarray(APPENDIX_B_Q_DIAG[12:15], dtype=float), np.asarray(APPENDIX_B_R_DIAG, dtype=float)


TRACKING_Q_E, TRACKING_R = _weights()
"""The weights of :func:`tracking_cost`: Appendix B's q13..15 on the position error (x, y, z) and
its R on the input deviation (T, Mx, My, Mz)."""


def tracking_cost(res) -> dict[str, Any]:
    """The tracking cost of a run (module docstring), per drone and for the swarm.

    Parameters
    ----------
    res : SimResult
        Simulated flight.

    Returns
    -------
    dict
        ``{"per_drone": {name: {"from_e", "from_du", "total"}}, "swarm_total"}``: the error term
        :math:`\\int e^T Q_e e\\,dt`, the input term :math:`\\int \\Delta u^T R \\Delta u\\,dt`
        and their sum; ``swarm_total`` sums the drones' totals.

    Examples
    --------
    A drone holding its setpoint at hover costs nothing:

    >>> from types import SimpleNamespace
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> p = np.zeros((11, 1, 3)); u = np.zeros((11, 1, 4)); u[..., 0] = 0.8 * 9.81
    >>> run = SimpleNamespace(t=t, pos_w=p, setpoint=p, u=u, mass_kg=np.array([0.8]), g=9.81,
    ...                       names=("L",), live_mask=lambda: None)
    >>> tracking_cost(run)["swarm_total"]
    0.0
    """
    from hiform.metrics import trapezoid

    t = np.asarray(res.t, dtype=float)
    e = np.asarray(res.setpoint, dtype=float) - np.asarray(res.pos_w, dtype=float)
    du = np.array(res.u, dtype=float, copy=True)
    du[..., 0] -= np.asarray(res.mass_kg, dtype=float) * float(res.g)
    ee = np.sum(TRACKING_Q_E * e * e, axis=-1)
    uu = np.sum(TRACKING_R * du * du, axis=-1)
    live = res.live_mask() if hasattr(res, "live_mask") else None
    if live is not None:
        ee, uu = np.where(live, ee, 0.0), np.where(live, uu, 0.0)
    from_e = trapezoid(ee, t, axis=0)
    from_du = trapezoid(uu, t, axis=0)
    per = {str(n): {"from_e": float(a), "from_du": float(b), "total": float(a + b)}
           for n, a, b in zip(res.names, from_e, from_du)}
    return {"per_drone": per, "swarm_total": float(np.sum(from_e + from_du))}
