"""Kinetic and potential energy of the swarm (Section VI, Fig. 10), ``KE_max``, ``t_PE`` and the
energy indices of Eqs. 32-33 (Table 4).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from hiform.dynamics import VX, VZ
from hiform.metrics.stepinfo import final_window_s, stepinfo
from hiform.result import SimResult

__all__ = [
    "kinetic_energy", "potential_energy", "ke_max", "t_pe", "EnergyIndices", "energy_indices",
]


def kinetic_energy(result: SimResult, *, per_drone: bool = False) -> np.ndarray:
    r"""Kinetic energy of the swarm, :math:`KE = \sum_i \tfrac12 m_i |v_i|^2` (Section VI).

    Parameters
    ----------
    result : SimResult or BatchResult
        Simulated flight; masses from ``result.mass_kg``. A batch gives a leading sample axis.
    per_drone : bool, optional
        Return each drone's energy instead of the total.

    Returns
    -------
    ndarray, shape (T,) or (T, N) (batch: (B, T) or (B, T, N))
        Translational kinetic energy [J] of the drones still in the formation at the end (a
        drone that failed in a sampled run counts as 0 throughout: the energies are the
        formation's after the last failure). The body velocity ``[vx vy vz]`` is the world velocity
        rotated into the body frame, so its norm is the speed.
    """
    v_b = result.x[..., VX:VZ + 1]
    ke = 0.5 * np.asarray(result.mass_kg)[..., np.newaxis, :] * np.einsum("...k,...k->...", v_b, v_b)
    ke = _live_only(result, ke)
    return ke if per_drone else ke.sum(axis=-1)


def potential_energy(result: SimResult, *, per_drone: bool = False) -> np.ndarray:
    r"""Potential energy of the swarm, :math:`PE = \sum_i m_i g Z_i` (Section VI, Z up, 0 at Z = 0).

    Parameters
    ----------
    result : SimResult or BatchResult
        Simulated flight (a batch gives a leading sample axis).
    per_drone : bool, optional
        Return each drone's energy instead of the total.

    Returns
    -------
    ndarray, shape (T,) or (T, N) (batch: (B, T) or (B, T, N))
        Gravitational potential energy [J] of the drones still in the formation at the end.
    """
    pe = np.asarray(result.mass_kg)[..., np.newaxis, :] * result.g * result.pos_w[..., 2]
    pe = _live_only(result, pe)
    return pe if per_drone else pe.sum(axis=-1)


def _live_only(result, e: np.ndarray) -> np.ndarray:
    """``e`` (T, N) with the drones that had left the formation by the end
    (:meth:`SimResult.final_formation_mask`) counted as 0 throughout: a run's energies are those
    of the formation that is left after the last failure, so that a drone leaving is not a step
    in the sum (a step a settling time would be read from)."""
    mask = getattr(result, "final_formation_mask", None)
    live = mask() if callable(mask) else None
    return e if live is None else np.where(live, e, 0.0)


def ke_max(result: SimResult) -> float:
    """Peak of the total kinetic energy, :math:`KE_{max}` of Eq. 32 and Table 4 [J]."""
    return float(np.max(kinetic_energy(result)))


def t_pe(result: SimResult, *, require_settled: bool = True, **stepinfo_kwargs: Any) -> float:
    """Settling time of the total potential energy, :math:`t_{PE}` of Eq. 33 and Table 4 [s].

    Parameters
    ----------
    result : SimResult
        Simulated flight.
    require_settled : bool, optional
        NaN unless the potential energy stayed in its band for the run's final window
        (:func:`hiform.metrics.stepinfo.final_window_s`: ``max(1 s, 0.2 T)``): a run cut off
        mid-climb has no settling time, although ``stepinfo`` on data, which takes the last
        sample as the final value, would give one. False: ``stepinfo``'s value as it is.
    **stepinfo_kwargs
        Passed to :func:`stepinfo` (``settling_threshold``, ``band``, ...); the defaults
        reproduce the paper's MATLAB ``stepinfo`` call.
    """
    t = np.asarray(result.t)
    t_s = stepinfo(t, potential_energy(result), **stepinfo_kwargs).settling_time
    if require_settled and np.isfinite(t_s) and t[-1] - t_s < final_window_s(t[-1] - t[0]) - 1e-9:
        return float("nan")
    return t_s


class EnergyIndices(NamedTuple):
    """Performance indices of Eqs. 32-33 [%]."""

    e_ke_pct: float
    """E_KE, Eq. 32."""
    e_pe_pct: float
    """E_PE, Eq. 33."""


def energy_indices(
    ke_max_lqr: float, ke_max_smc: float, t_pe_lqr: float, t_pe_smc: float
) -> EnergyIndices:
    r"""Kinetic and potential energy indices of Eqs. 32-33.

    .. math::

        E_{KE} = \frac{KE_{max,LQR} - KE_{max,SMC}}{KE_{max,LQR} + KE_{max,SMC}} \times 100\,\%,
        \qquad
        E_{PE} = \frac{t_{PE,LQR} - t_{PE,SMC}}{t_{PE,LQR}} \times 100\,\%.

    Parameters
    ----------
    ke_max_lqr, ke_max_smc : float
        Peak total kinetic energy with LQR-I and SMC-PD [J].
    t_pe_lqr, t_pe_smc : float
        Settling times of the total potential energy [s].

    Returns
    -------
    EnergyIndices
        ``(e_ke_pct, e_pe_pct)``; unpacks as a pair.

    Examples
    --------
    >>> idx = energy_indices(40.3168, 54.0619, 7.6156, 4.0202)  # Table 4, step
    >>> round(idx.e_ke_pct, 4), round(idx.e_pe_pct, 3)
    (-14.5638, 47.211)
    """
    e_ke = 100.0 * (ke_max_lqr - ke_max_smc) / (ke_max_lqr + ke_max_smc)
    e_pe = 100.0 * (t_pe_lqr - t_pe_smc) / t_pe_lqr
    return EnergyIndices(float(e_ke), float(e_pe))
