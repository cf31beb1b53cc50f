"""Controllers: the law protocol (:mod:`hiform.control.base`), SMC-PD and LQR-I, LTI filters.

:data:`CONTROLLERS` is the one list of built-in controllers, by the names users type, and
:data:`CONTROLLER_LABELS` their one set of display labels. The factories import their module on
first use, so that ``import hiform`` stays fast.
"""

from __future__ import annotations

__all__ = ["CONTROLLERS", "CONTROLLER_LABELS"]


def _lqr_integral():
    from hiform.control.lqr_integral import LqrIntegral
    return LqrIntegral()


def _smc_pd():
    from hiform.control.smc_pd import SmcPd
    return SmcPd()


CONTROLLERS = {"lqr-i": _lqr_integral, "smc-pd": _smc_pd}
"""Built-in controllers by the names users type: a factory of the default-designed controller."""

CONTROLLER_LABELS = {"lqr-i": "LQR-I", "smc-pd": "SMC-PD"}
"""Short display labels of the built-in controllers (tables, legends, messages)."""
