"""Quadratic control cost of each drone, as Table 8 is computed (docs/paper-notes.md, Errata)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiform.control.lqr_integral import APPENDIX_B_Q_DIAG, APPENDIX_B_R_DIAG
from hiform.dynamics import POS
from hiform.result import SimResult

__all__ = ["CostBreakdown", "control_cost", "trapezoid"]


def trapezoid(y: np.ndarray, x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Trapezoid rule along ``axis`` (as :func:`scipy.integrate.trapezoid`, without importing SciPy)."""
    y = np.moveaxis(np.asarray(y, dtype=float), axis, 0)
    dx = np.diff(np.asarray(x, dtype=float)).reshape((-1,) + (1,) * (y.ndim - 1))
    return np.sum(dx * (y[1:] + y[:-1]) / 2.0, axis=0)


@dataclass(frozen=True, slots=True, kw_only=True)
class CostBreakdown:
    """Quadratic cost of each drone, split as in Table 8.

    Attributes
    ----------
    from_e : ndarray, shape (N,)
        :math:`\\int e^T Q_e e\\,dt`, position error term.
    from_x : ndarray, shape (N,)
        :math:`\\int x^T Q_x x\\,dt`, state term (absolute position).
    from_u : ndarray, shape (N,)
        :math:`\\int u^T R u\\,dt`, input term (absolute thrust, not the deviation from hover).
    level : ndarray of int, shape (N,)
        Hierarchy level of each drone (for :meth:`per_level`).
    """

    from_e: np.ndarray
    from_x: np.ndarray
    from_u: np.ndarray
    level: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """Per-drone total, shape (N,)."""
        return self.from_e + self.from_x + self.from_u

    def per_level(self) -> dict[int, dict[str, float]]:
        """Mean per drone over the drones of each level, as Table 8 prints one value per group.

        Returns
        -------
        dict of int to dict
            ``level -> {"from_e", "from_x", "from_u", "total", "n_drones"}``.
        """
        out: dict[int, dict[str, float]] = {}
        for lv in np.unique(self.level):
            m = self.level == lv
            out[int(lv)] = {"from_e": float(self.from_e[m].mean()),
                            "from_x": float(self.from_x[m].mean()),
                            "from_u": float(self.from_u[m].mean()),
                            "total": float(self.total[m].mean()), "n_drones": float(m.sum())}
        return out

    def swarm_total(self) -> float:
        """Sum of the totals over all drones: the paper's quoted totals.

        See docs/paper-notes.md, Table 8.
        """
        return float(self.total.sum())


def control_cost(
    result: SimResult,
    q_diag: np.ndarray = APPENDIX_B_Q_DIAG,
    r_diag: np.ndarray = APPENDIX_B_R_DIAG,
) -> CostBreakdown:
    r"""Quadratic cost of each drone, as Table 8 is computed (docs/paper-notes.md, Errata).

    .. math::

        J_i = \int e_i^T Q_e e_i \,dt + \int x_i^T Q_x x_i \,dt + \int u_i^T R u_i \,dt,

    with :math:`e_i = r_i - p_i`, the error the controller integrates: setpoint minus position,
    except that where the result records the controller's own z reference (``aux["r_z"]``, LQR-I:
    the root's z setpoint after the prefilter :math:`1/(0.57 s + 1)`) that is used. Measured
    against the raw step instead, the leader's term is 2.6 times Table 8's.
    :math:`Q_x = \mathrm{diag}(q_{1..12})`, :math:`Q_e = \mathrm{diag}(q_{13..15})` and
    :math:`R = \mathrm{diag}(r)`. The caption of Table 8 writes derivatives of the signals, but its
    values are the integrals of the signals themselves (docs/paper-notes.md): the leader at
    Z = 10 m for 25 s gives :math:`10^3 \cdot 10^2 \cdot 25 = 2.5 \times 10^6` (Table 8: 2.55E+06)
    and hover thrust gives :math:`(mg)^2 \cdot 25 \approx 1540`. So ``x`` is the state with the
    absolute world position (not the error) and ``u`` the absolute input (not the deviation from
    hover). Integrals use the trapezoid rule over ``result.t``.

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    q_diag : ndarray, shape (15,), optional
        State weights in Eq. 7 order, then the weights of the three integral errors
        (Appendix B by default).
    r_diag : ndarray, shape (4,), optional
        Input weights (Appendix B by default).

    Returns
    -------
    CostBreakdown
        Per-drone terms; :meth:`CostBreakdown.per_level` gives Table 8's per-group values and
        :meth:`CostBreakdown.swarm_total` the quoted totals.
    """
    q_diag = np.asarray(q_diag, dtype=float)
    r_diag = np.asarray(r_diag, dtype=float)
    if q_diag.shape != (15,) or r_diag.shape != (4,):
        raise ValueError(f"q_diag must have shape (15,) and r_diag (4,); got {q_diag.shape}, "
                         f"{r_diag.shape}")
    ref = np.array(result.setpoint, dtype=float, copy=True)
    if "r_z" in result.aux:
        ref[..., 2] = result.aux["r_z"]
    e = ref - result.x[..., POS]
    from_e = trapezoid(np.sum(q_diag[12:15] * e * e, axis=-1), result.t, axis=0)
    from_x = trapezoid(np.sum(q_diag[:12] * result.x * result.x, axis=-1), result.t, axis=0)
    from_u = trapezoid(np.sum(r_diag * result.u * result.u, axis=-1), result.t, axis=0)
    return CostBreakdown(from_e=from_e, from_x=from_x, from_u=from_u,
                         level=np.asarray(result.level, dtype=int).copy())
