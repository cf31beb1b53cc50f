"""The dispatcher: from a :class:`~hiform.engine.problem.ClosedLoopProblem` to the compiled
loop that its method and thread count need (:mod:`hiform.engine.loop`)."""

from __future__ import annotations

import numpy as np

from hiform._laws import law_argument, outlined
from hiform.control.base import aux_size
from hiform.engine.bundles import Chunks, Grid, Linear, Modes, Record, Refs, Timing
from hiform.engine.loop import METHOD_CODES, Redo
from hiform.engine.problem import ClosedLoopProblem, linear_parts
from hiform.engine.rosw import ROSW_C2, ROSW_C3, tree_ids
from hiform.engine.threads import kernel_variant
from hiform.params import QuadParams

__all__ = ["integrate", "thread_chunks", "check_memory", "check_budget", "record_bytes", "ROSW_RK4_STABILITY",
           "MEMORY_FRACTION", "MAX_REDO_SUBSTEPS"]

MEMORY_FRACTION = 0.8
"""A run may use at most this fraction of the machine's memory (:func:`check_memory`)."""

MAX_REDO_SUBSTEPS = 2 ** 20
"""Most RK4 substeps a ROS34PW2 redo takes per step; a loop stiffer than that is refused in one line
(its reference grid would not fit in memory anyway: the memory check refuses most runs far earlier)."""

ROSW_RK4_STABILITY = 2.4
"""h * rate kept by the RK4 substeps that redo a ROS34PW2 step at a mode change (RK4 is stable
up to 2.78 on the real axis)."""


def _machine_memory_bytes() -> float:
    import os

    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not POSIX: no check
        return float("inf")


def check_budget(parts, *, what: str = "this run") -> None:
    """Refuse, in one line, what would not fit in :data:`MEMORY_FRACTION` of the machine's memory.

    ``parts`` lists ``(label, bytes, advice)`` for every array the run will allocate; the message
    gives the total, each part, the machine's memory and the advice of the largest part.
    """
    from hiform.errors import ConfigError

    parts = [(label, float(size), advice) for label, size, advice in parts]
    need, have = sum(size for _, size, _ in parts), _machine_memory_bytes()
    if need > MEMORY_FRACTION * have:
        gib = 2.0 ** 30
        listed = "; ".join(f"{label}: {size / gib:.3g} GiB" for label, size, _ in parts if size > 0)
        advice = max(parts, key=lambda part: part[1])[2]
        raise ConfigError(f"{what} needs {need / gib:.3g} GiB ({listed}), the machine has "
                          f"{have / gib:.3g} GiB: {advice}")


def record_bytes(n_rec: int, n: int, ns: int, na: int) -> float:
    """Bytes of the record of ``n_rec`` samples of ``n`` drones of ``ns`` states and ``na``
    diagnostics: state, input (4), setpoint (3) and diagnostics, in doubles."""
    return float(n_rec) * n * (ns + 4 + 3 + na) * 8


def check_memory(n_rec: int, n: int, ns: int, na: int, n_steps: int, n_refs: int,
                 per_step: int) -> None:
    """Refuse, with one line that says how much and what to change, a run of the continuous loop
    whose record and reference grids would not fit in :data:`MEMORY_FRACTION` of the machine's
    memory (:func:`check_budget`).

    ``n_rec`` recorded samples of ``n`` drones of ``ns`` states and ``na`` diagnostics;
    ``n_steps`` integration steps, ``n_refs`` distinct references sampled ``per_step`` times a
    step (setpoints and their derivatives, and the grid of their times).
    """
    fine = float(per_step) * n_steps + per_step + 1
    grids = fine * 8 + float(n_refs) * fine * 3 * 8 * 2
    advice = "record fewer samples (--record-every) or take a coarser step (--dt, --substeps)"
    check_budget([(f"{n_rec} recorded samples of {n} drones", record_bytes(n_rec, n, ns, na), advice),
                  (f"{n_steps} integration steps of reference", grids, advice)])


def thread_chunks(n: int, threads: int | None) -> np.ndarray:
    """Chunk bounds ``[0, ..., n]`` of the drones for ``threads`` threads (one chunk: serial).

    One formation is split over threads only on request: its drones are coupled at every step,
    so the threads meet at several barriers per step, which pays on an idle machine (1.6x on 2
    cores at 1,000 drones) and costs up to 50x when another process holds a core. Batches of
    independent samples are split by sample instead, without barriers (:mod:`hiform.batch`).
    """
    threads = 1 if threads is None else max(1, min(checked_threads(threads), n))
    return np.linspace(0, n, threads + 1).round().astype(np.int64)


def checked_threads(threads) -> int:
    """``threads`` as an integer >= 1, capped (with a warning) at the machine's CPU count."""
    import os
    import warnings

    from hiform.errors import ConfigError, HiformWarning, shown

    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ConfigError(f"threads must be an integer >= 1, got {shown(threads)}")
    cpus = os.cpu_count() or 1
    if threads > cpus:
        warnings.warn(f"threads = {threads} is more than this machine's {cpus} CPUs: using {cpus}",
                      HiformWarning, stacklevel=4)
        return cpus
    return int(threads)


def _rosw_redo(prob: ClosedLoopProblem, kernel, law, h: float) -> Redo:
    """RK4 substeps per tree for ROS34PW2's redo: the smallest power of two that keeps RK4
    stable on the tree's fastest thrust loop (16 for the paper's drones at h = 10 ms)."""
    n, ns = prob.z0.shape
    p = prob.plant
    rates = kernel.rosw.stiff_rates(outlined(law), prob.cp, p.params, p.thrust_gain, ns,
                                    aux_size(prob.controller))
    tree = tree_ids(prob.leader)
    tree_rate = np.zeros(n)
    np.maximum.at(tree_rate, tree, rates)
    need = np.maximum(1.0, h * tree_rate / ROSW_RK4_STABILITY)
    if not np.all(np.isfinite(need)) or need.max() > MAX_REDO_SUBSTEPS:
        from hiform.errors import ConfigError

        raise ConfigError(f"the stiffest thrust loop of this controller ({np.max(rates):.3g} 1/s) needs "
                          f"{np.max(need):.3g} RK4 substeps to redo a ROS34PW2 step of {h:g} s, more than hiform "
                          f"takes ({MAX_REDO_SUBSTEPS:,}): lower the switching gains or take a finer step (--dt, "
                          f"--substeps)")
    mtree = (2 ** np.ceil(np.log2(need) - 1e-12)).astype(np.int64)[tree]
    return _redo(mtree)


def _redo(mtree: np.ndarray) -> Redo:
    """The :data:`~hiform.engine.loop.Redo` bundle of ``mtree``, with its scratch arrays."""
    n = mtree.shape[0]
    return Redo(int(mtree.max()), mtree, np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.int64))


def integrate(prob: ClosedLoopProblem, n_out: int, h: float, substeps: int, method: str,
              record_every: int, model: QuadParams, threads: int | None, outs=None):
    """Run the compiled loop on ``prob``; returns ``(status, n_recorded, drone, step,
    component)``, the final state and the :data:`~hiform.engine.bundles.Record` (``outs``,
    when given, is written in place)."""
    n, ns = prob.z0.shape
    ctrl = prob.controller
    na = len(ctrl.aux_names)
    law = law_argument(ctrl.law)
    n_steps = n_out * substeps
    code = METHOD_CODES[method]
    bounds = thread_chunks(n, threads)
    kind = prob.kernel
    if len(bounds) > 2 and kind == "cached":
        kind = "threaded"  # threaded stages: compiled in the session
    kernel = kernel_variant(kind)
    redo = _rosw_redo(prob, kernel, law, h) if code == 2 else _redo(np.ones(n, dtype=np.int64))
    mfb = redo.mfb
    n_rec = n_out // record_every + 1
    n_refs = len(prob.distinct_references()[0])
    check_memory(0 if outs is not None else n_rec, n, ns, na, n_steps, n_refs,
                 2 * mfb + (2 if code == 2 else 0))
    if code == 2:
        # The two interior stage times of every step.
        stage_t = (np.arange(n_steps)[:, None] + np.array([ROSW_C2, ROSW_C3])) * h
        ref_sr, ref_srd, _ = prob.reference_rows(stage_t.reshape(-1))
    else:
        ref_sr = ref_srd = np.zeros((1, 1, 3))
    # i / (2 mfb) * h: the same times, bit for bit, whatever power of two mfb is (batch = single).
    t_fine = np.arange(2 * mfb * n_steps + 2 * mfb + 1) / (2 * mfb) * h
    ref_r, ref_rd, ref_id = prob.reference_rows(t_fine)
    refs = Refs(Grid(ref_r, ref_rd, 2 * mfb), Grid(ref_sr, ref_srd, 2))
    if code == 0:
        cls, mats = linear_parts(prob, h, model)
    else:
        cls, mats = np.zeros(n, dtype=np.int64), (np.zeros((1, ns, ns)),) * 3
    lin = Linear(cls, *mats)
    modes = Modes(int(ctrl.n_modes), na)
    if outs is None:
        outs = (np.zeros((n_rec, n, ns)), np.zeros((n_rec, n, 4)), np.zeros((n_rec, n, 3)),
                np.zeros((n_rec, n, na)))
    out = Record(*outs)
    z = prob.z0.copy()
    drones = prob.drones(ref_id)
    timing = Timing(float(h), int(substeps), int(n_out), int(record_every))
    loop = kernel.loop
    if len(bounds) <= 2 and code == 0:
        result = loop.run_etd2(law, timing, z, drones, refs, lin, modes, out)
    elif len(bounds) <= 2 and code == 2:
        result = loop.run_rosw(law, timing, z, drones, refs, modes, redo,
                               Chunks(bounds, np.zeros((0, 3))), out)
    else:
        result = loop.run_staged(law, loop.STAGED_METHODS[code], timing, z, drones, refs, lin, modes, redo,
                                 Chunks(bounds, np.zeros((n, 3))), out)
    return (*result, z, out)

