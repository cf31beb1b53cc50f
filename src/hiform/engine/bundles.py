"""The engine's named bundles: the plain arrays of the closed loop, grouped by concept.

Numba compiles named tuples of arrays (not dataclasses), so the public objects (formation,
controller, case, reference) are converted once, in :mod:`hiform.engine.problem`, into these
bundles, and every compiled function takes a few bundles instead of dozens of loose arrays.
Fields keep the names the kernel reads them by; shapes use N drones, ns = 12 + nc states per
drone (plant and controller memory), K distinct references and M reference samples.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from hiform._jit import njit

__all__ = ["Tree", "Plant", "Disturbance", "Drones", "Grid", "Refs", "Linear", "Modes",
           "Record", "Eval", "Scratch", "make_scratch", "make_eval", "Chunks", "Timing"]

Tree = namedtuple("Tree", ["order", "leader", "ref_id", "offset", "x0"])
"""The hierarchy: ``order`` (N,) drones with every leader before its followers; ``leader`` (N,)
(-1 for a root); ``ref_id`` (N,) the reference row of each root (-1 for followers);
``offset`` (N, 3) [m] from the leader; ``x0`` (N, 3) [m] initial positions."""

Plant = namedtuple("Plant", ["params", "gain"])
"""The plant: ``params`` (N, 8) per-drone :meth:`hiform.params.QuadParams.as_array` rows and
``gain`` (N,) the thrust gain K of ``T_real = K T + S``."""

Disturbance = namedtuple("Disturbance", ["amp", "onset"])
"""The thrust step S: ``amp`` (N,) [N], from ``onset`` (N,) [s] on (inf: never)."""

Drones = namedtuple("Drones", ["tree", "cp", "plant", "dist"])
"""Everything per drone: the :data:`Tree`, the controller's parameter rows ``cp`` (N, n_params),
the :data:`Plant` and the :data:`Disturbance`."""

Grid = namedtuple("Grid", ["r", "rd", "per_step"])
"""Reference setpoints ``r`` and their derivatives ``rd``, (K, M, 3), sampled ``per_step``
times per integration step (ETD2 and RK4: every half step; ROS34PW2's stage grid: its two
interior stage times)."""

Refs = namedtuple("Refs", ["steps", "stages"])
"""The two reference :data:`Grid` s: ``steps`` (every ``h / per_step``) and ``stages`` (the
interior stage times of ROS34PW2, ``per_step = 2``; a dummy for the other methods)."""

Linear = namedtuple("Linear", ["cls", "LT", "E1T", "E2T"])
"""ETD2's linear parts: drone i uses matrix ``cls[i] * n_modes + mode``; ``LT``, ``E1T``,
``E2T`` (K, ns, ns) are the Jacobian, ``h phi1(hL)`` and ``h phi2(hL)``, stored transposed."""

Modes = namedtuple("Modes", ["n", "slot"])
"""The law's linearisation modes: ``n`` of them; the law writes its current one into
``aux[slot]`` when ``n > 1`` (:class:`hiform.control.base.ControllerProtocol`)."""

Record = namedtuple("Record", ["z", "u", "sp", "aux"])
"""The recorded samples: ``z`` (R, N, ns), ``u`` (R, N, 4), ``sp`` (R, N, 3), ``aux`` (R, N, na)."""

Eval = namedtuple("Eval", ["F", "U", "AUX", "sp"])
"""One evaluation of the closed loop of all drones: derivative ``F`` (N, ns), commanded inputs
``U`` (N, 4), the law's diagnostics and mode ``AUX`` (N, na), setpoints ``sp`` (N, 3)."""

Chunks = namedtuple("Chunks", ["bounds", "wv"])
"""Drones split over threads: chunk c is ``order[bounds[c]:bounds[c + 1]]`` (``[0, N]``: one
thread); ``wv`` (N, 3) the world velocities the threaded evaluation shares."""

Timing = namedtuple("Timing", ["h", "substeps", "n_out", "record_every"])
"""The time grid: step ``h`` [s], ``substeps`` steps per output step, ``n_out`` output steps,
every ``record_every``-th of them recorded."""

Scratch = namedtuple("Scratch", ["x", "c", "fx", "fc", "sp", "spd", "x0", "u", "aux", "ubuf",
                                 "gx", "gsp", "gspd", "acc"])
"""One drone's buffers, allocated once per run (and thread): nothing in the time loop
allocates (an allocation per step cost up to 0.5 us each). ``x`` (12,) and ``c`` (nc,) its
state, ``fx``/``fc`` their derivatives, ``sp``/``spd`` (3,) its setpoint and setpoint
velocity, ``x0`` (3,) its initial position, ``u`` (4,) the commanded and ``ubuf`` (4,) the
applied input, ``aux`` (na,), ``gx`` (ns,), ``gsp``/``gspd`` (3,) the stiff thrust gradient,
``acc`` (ns,) a matrix-vector product."""


@njit(inline="always")
def make_scratch(ns, na):
    """A :data:`Scratch` for drones of ``ns`` states whose law writes ``na`` aux slots."""
    nc = ns - 12
    return Scratch(np.zeros(12), np.zeros(nc), np.zeros(12), np.zeros(nc), np.zeros(3),
                   np.zeros(3), np.zeros(3), np.zeros(4), np.zeros(max(na, 1)), np.zeros(4),
                   np.zeros(ns), np.zeros(3), np.zeros(3), np.zeros(ns))


@njit(inline="always")
def make_eval(n, ns, na):
    """A zeroed :data:`Eval` for ``n`` drones."""
    return Eval(np.zeros((n, ns)), np.zeros((n, 4)), np.zeros((n, na)), np.zeros((n, 3)))
