"""hiform: distributed control of hierarchical formations of quadcopter drones.

The curated entry points; everything else lives in its module (``hiform.dynamics``,
``hiform.control``, ``hiform.metrics``, ...). ``hiform.simulate`` is the function of
:mod:`hiform.simulation`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from hiform import metrics  # noqa: E402
from hiform.batch import BatchResult, monte_carlo, simulate_batch  # noqa: E402
from hiform.formation import Formation, load_formation, paper_formation, save_formation  # noqa: E402
from hiform.result import ExitStatus, SimResult  # noqa: E402
from hiform.simulation import simulate  # noqa: E402

__all__ = ["__version__", "simulate", "simulate_batch", "monte_carlo", "BatchResult", "SimResult",
           "ExitStatus", "Formation", "paper_formation", "load_formation", "save_formation",
           "metrics"]
