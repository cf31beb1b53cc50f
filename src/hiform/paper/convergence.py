"""The step-halving check of an SMC-PD figure: rerun with twice the substeps, compare t_PE.

SMC-PD's thrust loop is stiff inside its boundary layer (docs/paper-notes.md, "SMC-PD unknowns
and hiform's calibration"), so a figure of a fixed-step SMC-PD run counts only if halving the
integration step (twice the substeps per 0.01 s output step) moves the settling time of the
potential energy, :math:`t_{PE}`, by less than :data:`CONVERGENCE_TOL_S`. The same check runs in
``hiform reproduce`` (:mod:`hiform.paper.jobs`, :mod:`hiform.paper.aggregate`), in the
calibration study (:func:`hiform.paper.smc_study.evaluate`) and is quoted in the report.
"""

from __future__ import annotations

__all__ = ["CONVERGENCE_TOL_S", "halved_step_substeps", "t_pe_converged"]

CONVERGENCE_TOL_S = 0.01
"""Largest change of t_PE [s] when the integration step is halved, for an SMC-PD figure to count."""


def halved_step_substeps(substeps: int) -> int:
    """Substeps per output step of the rerun with the integration step halved (twice ``substeps``).

    Examples
    --------
    >>> halved_step_substeps(1)
    2
    """
    return 2 * int(substeps)


def t_pe_converged(t_pe_s: float, t_pe_halved_s: float) -> bool:
    """Whether t_PE moved by less than :data:`CONVERGENCE_TOL_S` when the step was halved.

    Parameters
    ----------
    t_pe_s : float
        t_PE of the run at its own step [s].
    t_pe_halved_s : float
        t_PE of the rerun with the step halved [s].

    Examples
    --------
    >>> t_pe_converged(4.0203, 4.0204), t_pe_converged(4.02, 4.10)
    (True, False)
    """
    return bool(abs(t_pe_halved_s - t_pe_s) < CONVERGENCE_TOL_S)
