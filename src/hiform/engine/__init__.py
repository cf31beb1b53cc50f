"""hiform's engine: the closed loop of every drone, compiled and integrated in fixed steps.

* :mod:`~hiform.engine.problem` -- the public objects (formation, controller, reference, case)
  as plain arrays, once, at the engine's edge; ETD2's linear parts.
* :mod:`~hiform.engine.bundles` -- the named tuples of arrays the compiled code takes.
* :mod:`~hiform.engine.rhs` -- the closed-loop right-hand side of one drone and of all.
* :mod:`~hiform.engine.etd2`, :mod:`~hiform.engine.rk4`, :mod:`~hiform.engine.rosw` -- one
  module per integrator.
* :mod:`~hiform.engine.loop` -- the time loops, one entry point per way of stepping, so that a
  run compiles only what it uses.
* :mod:`~hiform.engine.dispatch` -- the dispatcher (:func:`integrate`); :mod:`~hiform.engine.threads` -- the
  session-compiled variants (threads, user laws without a cache key, plain Python).
* :mod:`~hiform.engine.sampled` -- the sampled-data loop (laws at their sample instants, inputs
  held, links, faults, the ground); :mod:`~hiform.engine.sampling` -- its time grid, bundles and
  entry point (:func:`~hiform.engine.sampling.integrate_sampled`).
"""

from __future__ import annotations

from hiform.engine.dispatch import ROSW_RK4_STABILITY, integrate, thread_chunks
from hiform.engine.loop import METHOD_CODES
from hiform.engine.problem import ClosedLoopProblem, closed_loop_problem, get_controller
from hiform.engine.rhs import STATUS_NONFINITE, STATUS_OK, STATUS_RANGE

__all__ = ["integrate", "thread_chunks", "ROSW_RK4_STABILITY", "METHOD_CODES",
           "ClosedLoopProblem", "closed_loop_problem", "get_controller", "STATUS_OK",
           "STATUS_NONFINITE", "STATUS_RANGE"]
