"""SMC-PD's unpublished parameters fitted to every published SMC-PD number (issue 15, items 3-4).

The paper publishes, for SMC-PD, Table 4's KE_max and t_PE of the step, the 8 curve and the
spiral, and the SMC columns of Tables 5-7 (pair distances d_min). It does not publish the
switching gains, the altitude surface's slope c_T or how the z PD enters the thrust law
(docs/paper-notes.md, "SMC-PD unknowns and hiform's calibration"). This module fits, for each
reading of the altitude channel in :data:`READING_LABELS`, the parameters of :data:`PARAMS`
with ``hiform tune`` (:func:`spec_dict` builds the spec), on all three references and on each
pair of them (:data:`FOLDS`: fit on two references, check the third).

**The loss.** For a set of references :math:`R`,

.. math::

    L_R = \\sum_{r \\in R} \\Big[ \\Big(\\frac{KE_r - KE_r^p}{\\sigma_{rel} KE_r^p}\\Big)^2
          + \\Big(\\frac{t_r - t_r^p}{\\sigma_{rel} t_r^p}\\Big)^2
          + \\frac{1}{n_r} \\sum_{(a,b)} \\Big(\\frac{d_{ab} - d_{ab}^p}{\\sigma_d}\\Big)^2 \\Big]

with :math:`KE_r, t_r` SMC-PD's KE_max and t_PE on reference :math:`r` (Table 4;
:math:`t_r` is the run's duration if it does not settle), :math:`d_{ab}` the minimum distance of
pair :math:`(a, b)` over the :math:`n_r` pairs of the reference's distance table (Table 5, 6 or
7) that :data:`hiform.paper.published.UNRELIABLE_PAIRS` leaves, :math:`p` the paper's value,
:data:`SIGMA_REL` = 0.10 and :data:`SIGMA_D_M` = 0.05 m: a 10 % deviation of a Table 4 entry
weighs as much as an rms deviation of 0.05 m over a distance table. (With
:math:`\\sigma_{rel} = 1` Table 4 would weigh less than 1 % of the loss at the default, 0.08
against 8.8, and the fit would give Table 4 up for Table 5.) :func:`loss` computes it from
flown records; :func:`spec_dict` states the same sum as ``hiform tune`` objective terms.

**Residuals per table** (:func:`residuals`): Table 4's root mean square relative deviation over
the entries of the references taken, and for each distance table the mean and the worst
|d_min - paper| over its reliable pairs.

The fitted parameters ship in ``hiform/data/smc_calibration.json`` (parameters only, written by
``scripts/calibrate_smc.py``); :func:`refly_reading` flies a reading's settings before and after
calibration and :func:`calibration_section` turns the records into metrics.json's
``smc_calibration`` entry. Published values are only compared with: no simulation reads them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any, Mapping, Sequence

import numpy as np

from hiform.paper import published

__all__ = ["SIGMA_REL", "SIGMA_D_M", "EXTRA_READINGS", "READING_LABELS", "calibration_reading",
           "PARAMS", "Fold", "FOLDS", "fold",
           "spec_dict", "settings_with", "reference_record", "fly_records", "loss", "residuals",
           "load_calibration", "shipped_readings", "refly_reading", "calibration_section",
           "improves_every_table", "ke_gap_j"]

SIGMA_REL = 0.10
"""Scale of a Table 4 entry's relative deviation in the loss (10 %)."""

SIGMA_D_M = 0.05
"""Scale of a distance deviation in the loss [m]."""

EXTRA_READINGS: list[dict] = [
    {"label": "pd-error-cT4-series",
     "description": "as pd-error-cT4 (e_T = -PD_z, c_T = 4) with the lead in series after the PD, "
                    "K_T calibrated",
     "settings": dict(c=(4.0, 4.0, 8.0, 0.5), k_factors=(13.15, 3.0, 3.0, 3.0),
                      thrust_mode="pd-error", lead_mode="series", d_mode="error")},
    {"label": "error-cT4-series",
     "description": "as error-cT4 (s_T on the position error, PD_z unused, c_T = 4) with the lead "
                    "in series after the x/y PD, K_T calibrated",
     "settings": dict(c=(4.0, 4.0, 8.0, 0.5), k_factors=(13.14, 3.0, 3.0, 3.0),
                      thrust_mode="error", lead_mode="series", d_mode="error")},
]
"""Readings calibrated here that :data:`hiform.paper.smc_study.READINGS` does not list: its
``pd-error`` and ``error`` readings with the lead in series instead of on the P path. Their K_T
factors are :func:`hiform.paper.smc_study.calibrate_k_t`'s (step KE_max = 54.0619 J, the way
READINGS' are made), rounded to 4 significant digits; not the paper's."""

READING_LABELS = ("rate-cT13.72-series", "rate-cT8-ppath", "pd-error-cT4-series", "pd-error-cT4",
                  "error-cT4-series", "error-cT4")
"""The readings of the altitude channel calibrated, three thrust-channel structures each with
the lead compensator in series after the PD (Eq. 19's text) and on the P path only: PD_z as
climb-rate demand (``rate``; ``rate-cT13.72-series`` is today's default), the z PD output as the
surface's error (``pd-error``), and the position error itself with PD_z unused (``error``)."""


def calibration_reading(label: str) -> dict:
    """The reading ``label`` of :data:`hiform.paper.smc_study.READINGS` or :data:`EXTRA_READINGS`."""
    from hiform.paper import smc_study

    for r in EXTRA_READINGS:
        if r["label"] == label:
            return r
    return smc_study.reading(label)


PARAMS = (
    {"key": "smc-pd.k_factors.0", "low": 5.0, "high": 200.0, "log": True},    # K_T / bound
    {"key": "smc-pd.c.0", "low": 1.0, "high": 40.0, "log": True},             # c_T
    {"key": "smc-pd.k_factors.1", "low": 1.5, "high": 10.0, "log": True},     # K_Mx / bound
    {"key": "smc-pd.k_factors.2", "low": 1.5, "high": 10.0, "log": True},     # K_My / bound
    {"key": "smc-pd.beta.0", "low": 0.02, "high": 1.0, "log": True},          # beta_T
)
"""The fitted parameters as ``hiform tune`` ``[[param]]`` tables (K_M below 1.5 x the bounds
diverges in every reading, smc_study's ``appendix-bounds``)."""


@dataclass(frozen=True)
class Fold:
    """A fit: the references it is fitted on (``train``) and the one it is checked on."""

    name: str
    train: tuple
    held_out: str | None = None


FOLDS = (Fold("all", published.PAPER_REFERENCES),
         *(Fold(f"hold-out-{ref}", tuple(r for r in published.PAPER_REFERENCES if r != ref), ref)
           for ref in published.PAPER_REFERENCES))
"""The full fit (all three references) and the three out-of-sample folds."""


def fold(name: str) -> Fold:
    """The entry of :data:`FOLDS` called ``name``."""
    for f in FOLDS:
        if f.name == name:
            return f
    raise KeyError(f"no calibration fold {name!r}; known: {', '.join(f.name for f in FOLDS)}")


def _reading_settings(label: str) -> dict:
    return dict(calibration_reading(label)["settings"])


def spec_dict(label: str, fold_: Fold, *, trials: int, seed: int = 1, batch: int = 8,
              startup_trials: int = 16) -> dict:
    """The ``hiform tune`` spec (as a dict, TOML-ready) fitting reading ``label`` on
    ``fold_.train``: trial 0 flies the reading's settings, the objective is :math:`L_R`."""
    base: dict[str, Any] = {"controller": "smc-pd"}
    for k, v in _reading_settings(label).items():
        base[f"smc-pd.{k}"] = list(v) if isinstance(v, (tuple, list)) else v
    n = len(fold_.train)
    w4 = n / SIGMA_REL ** 2        # "mean" over the n scenarios times n: the sum over them
    return {
        "description": f"SMC-PD reading {label} fitted to Tables 4-7 on {', '.join(fold_.train)} "
                       f"(hiform.paper.smc_calibration, fold {fold_.name})",
        "seed": seed, "sampler": "tpe", "trials": trials, "batch": batch,
        "startup_trials": startup_trials, "base": base,
        "scenario": [{"name": ref, "reference": ref} for ref in fold_.train],
        "param": [dict(p) for p in PARAMS],
        "objective": [{"name": "loss", "term": [
            {"metric": "KE_max_J", "target": "paper", "relative": True, "over": "mean", "weight": w4},
            {"metric": "t_PE_s", "target": "paper", "relative": True, "over": "mean", "weight": w4},
            {"metric": "d_min", "target": "paper", "scale": SIGMA_D_M, "over": "mean",
             "weight": float(n)}]}],
        "constraints": {"min_separation_m": 0.0},   # the paper's own SMC-PD flights come to 0.5 m
    }


def settings_with(label: str, params: Mapping[str, float]) -> dict:
    """:class:`~hiform.control.smc_pd.SmcPd` keywords of reading ``label`` with tuned
    ``params`` (``smc-pd.<field>.<i>`` keys of :data:`PARAMS`) applied."""
    from hiform.control.smc_pd import SmcPd

    s = _reading_settings(label)
    default = SmcPd()
    for key, value in params.items():
        _, name, idx = key.split(".")
        vec = list(s.get(name, getattr(default, name)))
        vec[int(idx)] = float(value)
        s[name] = tuple(vec)
    return s


# ---------------------------------------------------------------- records, loss, residuals
def reference_record(res, reference: str) -> dict:
    """One flight's SMC-PD numbers against the paper's: ``KE_max_J``, ``t_PE_s`` (the duration
    if it does not settle, as ``hiform tune`` counts it), the paper's two values and
    ``d_dev_m`` (ours minus the paper's, per reliable pair of the reference's distance table)."""
    from hiform import metrics
    from hiform.paper import smc_study

    row = published.table4(reference)
    rec: dict[str, Any] = {"status": res.status.value, "KE_max_paper_J": float(row["KE_max_smc_pd_J"]),
                           "t_PE_paper_s": float(row["t_PE_smc_pd_s"])}
    if res.status.value != "success":
        rec.update(KE_max_J=math.nan, t_PE_s=math.nan, d_dev_m={})
        return rec
    t = metrics.t_pe(res)
    rec["KE_max_J"] = float(metrics.ke_max(res))
    rec["t_PE_s"] = float(t) if math.isfinite(t) else float(res.t[-1])
    rec["d_dev_m"] = {k: float(v) for k, v in
                      smc_study.distance_deviations(metrics.min_distances(res), reference).items()}
    return rec


def fly_records(settings: Mapping, references: Sequence[str] = published.PAPER_REFERENCES) -> dict:
    """:func:`reference_record` of SMC-PD with ``settings`` on each reference (its default
    duration, ``hiform run``'s)."""
    from hiform.control.smc_pd import SmcPd
    from hiform.simulation import simulate

    return {ref: reference_record(simulate(controller=SmcPd(**settings), reference=ref), ref)
            for ref in references}


def _rel(rec: Mapping) -> tuple[float, float]:
    return ((rec["KE_max_J"] - rec["KE_max_paper_J"]) / rec["KE_max_paper_J"],
            (rec["t_PE_s"] - rec["t_PE_paper_s"]) / rec["t_PE_paper_s"])


def loss(records: Mapping[str, Mapping], references: Sequence[str]) -> float:
    """:math:`L_R` (module docstring) of the records of ``references``; inf if a flight failed."""
    total = 0.0
    for ref in references:
        rec = records[ref]
        if rec["status"] != "success" or not rec["d_dev_m"]:
            return math.inf
        total += sum((x / SIGMA_REL) ** 2 for x in _rel(rec))
        total += float(np.mean([(v / SIGMA_D_M) ** 2 for v in rec["d_dev_m"].values()]))
    return total


def residuals(records: Mapping[str, Mapping], references: Sequence[str]) -> dict:
    """Residuals per table over ``references``: ``table4`` (``rms_rel`` over their Table 4
    entries) and, per reference, ``table5``/``table6``/``table7`` (``mean_m``, ``worst_m`` of
    |d_min - paper|, ``pairs``); a failed flight gives None. Also ``loss`` (:func:`loss`)."""
    out: dict[str, Any] = {"loss": loss(records, references)}
    rel = []
    for ref in references:
        rec = records[ref]
        key = f"table{published.DISTANCE_TABLE_NUMBER[ref]}"
        if rec["status"] != "success" or not rec["d_dev_m"]:
            out[key] = None
            rel.append(math.nan)
            continue
        rel.extend(_rel(rec))
        dev = np.abs(list(rec["d_dev_m"].values()))
        out[key] = {"mean_m": float(dev.mean()), "worst_m": float(dev.max()), "pairs": int(dev.size)}
    out["table4"] = {"rms_rel": float(np.sqrt(np.mean(np.square(rel))))}
    return out


# ---------------------------------------------------------------- the shipped calibration
@lru_cache(maxsize=1)
def _shipped() -> str:
    return resources.files("hiform").joinpath("data/smc_calibration.json").read_text(encoding="utf-8")


def load_calibration(text: str | None = None) -> dict:
    """The shipped calibration (``hiform/data/smc_calibration.json``), or ``text`` parsed:
    ``readings -> label -> fits -> fold name -> {"params": {key: value}, ...}`` plus the
    command, seed and trial counts that made it."""
    d = json.loads(_shipped() if text is None else text)
    for label, r in d["readings"].items():
        for name, f in r["fits"].items():
            fo = fold(name)
            if list(f["train"]) != list(fo.train) or f.get("held_out") != fo.held_out:
                raise ValueError(f"smc_calibration.json: {label} {name}: train/held_out disagree with FOLDS")
            if set(f["params"]) != {p["key"] for p in PARAMS}:
                raise ValueError(f"smc_calibration.json: {label} {name}: params are not {[p['key'] for p in PARAMS]}")
    return d


def shipped_readings() -> list[str]:
    """Labels of the readings in the shipped calibration (none if it cannot be read)."""
    try:
        return list(load_calibration()["readings"])
    except (OSError, ValueError, KeyError):
        return []


def ke_gap_j(records: Mapping[str, Mapping]) -> float:
    """The curves' mean KE_max minus the step's [J] (the paper's Table 4: +1.40 J for SMC-PD)."""
    return (records["eight"]["KE_max_J"] + records["spiral"]["KE_max_J"]) / 2 - records["step"]["KE_max_J"]


def _flown(records: Mapping[str, Mapping]) -> dict:
    """KE_max and t_PE per reference flown, and :func:`ke_gap_j` (None unless all three were
    flown): what a settings' flights gave."""
    return {"KE_max_J": {r: rec["KE_max_J"] for r, rec in records.items()},
            "t_PE_s": {r: rec["t_PE_s"] for r, rec in records.items()},
            "ke_gap_J": ke_gap_j(records) if set(published.PAPER_REFERENCES) <= set(records) else None}


def refly_reading(label: str, calibration: Mapping | None = None, *, in_sample: bool = True) -> dict:
    """Reading ``label`` flown on the three references before calibration (its settings in
    :data:`~hiform.paper.smc_study.READINGS` or :data:`EXTRA_READINGS`) and with each shipped
    fit: ``{"before": records, "fits": {fold name: {"params": ..., "records": ...}}}`` (records
    of :func:`reference_record` by reference). The full fit flies all three references; a fold
    its held-out one, and with ``in_sample`` its training ones too (``hiform reproduce`` leaves
    them out: the report shows the folds out of sample, docs/tune/ in sample too)."""
    cal = load_calibration() if calibration is None else calibration
    entry = cal["readings"][label]
    out: dict[str, Any] = {"label": label, "before": fly_records(_reading_settings(label)), "fits": {}}
    for name, f in entry["fits"].items():
        fo = fold(name)
        refs = (published.PAPER_REFERENCES if fo.held_out is None or in_sample else (fo.held_out,))
        out["fits"][name] = {"params": dict(f["params"]),
                             "records": fly_records(settings_with(label, f["params"]), refs)}
    return out


_TABLES = ("table4", "table5", "table6", "table7")


def improves_every_table(after: Mapping, before: Mapping) -> bool:
    """Whether residuals ``after`` (of :func:`residuals`, all three references) are below
    ``before`` in every one of Tables 4-7: Table 4's rms and Tables 5-7's mean and worst."""
    if any(after.get(t) is None or before.get(t) is None for t in _TABLES):
        return False
    if not after["table4"]["rms_rel"] < before["table4"]["rms_rel"]:
        return False
    return all(after[t][k] < before[t][k] for t in _TABLES[1:] for k in ("mean_m", "worst_m"))


def calibration_section(requested: bool, payloads: Mapping[str, Mapping] | None = None,
                        calibration: Mapping | None = None) -> dict:
    """metrics.json's ``smc_calibration`` entry from :func:`refly_reading` payloads by label.

    Per reading: ``before`` (its residuals on all three references), ``before_by_reference``
    (on each alone) and ``before_flown`` (:func:`_flown`), and per fit ``params``,
    ``in_sample`` (residuals on its training references; None where they were not flown),
    ``out_of_sample`` (on the held-out one; None for the full fit) and ``flown``.
    ``paper_ke_gap_J`` is the paper's :func:`ke_gap_j` and ``paper_step_KE_max_J`` its step
    KE_max, for comparison. ``qualifies``: the
    readings whose full fit lowers every one of Tables 4-7 against today's default
    (:func:`improves_every_table`); ``default_is_calibrated``: whether
    :class:`~hiform.control.smc_pd.SmcPd`'s defaults are one of those fits.
    """
    sec: dict[str, Any] = {"requested": requested, "available": False, "readings": []}
    if not requested:
        return sec
    from hiform.paper import smc_study

    try:
        cal = load_calibration() if calibration is None else calibration
    except (OSError, ValueError, KeyError) as exc:
        sec["message"] = f"the shipped calibration cannot be read: {exc}"
        return sec
    refs = published.PAPER_REFERENCES
    sec.update(available=True, loss={"sigma_rel": SIGMA_REL, "sigma_d_m": SIGMA_D_M},
               default_reading=smc_study.DEFAULT_READING,
               fit={k: cal.get(k) for k in ("command", "seed", "sampler", "trials", "wall_s")})
    payloads = payloads or {}
    default_before = None
    if smc_study.DEFAULT_READING in payloads:
        default_before = residuals(payloads[smc_study.DEFAULT_READING]["before"], refs)
    for label in cal["readings"]:
        p = payloads.get(label)
        if p is None:
            continue
        rd = {"label": label, "description": calibration_reading(label).get("description", ""),
              "before_params": _params_of(_reading_settings(label)),
              "before": residuals(p["before"], refs), "before_flown": _flown(p["before"]),
              "before_by_reference": {r: residuals(p["before"], (r,)) for r in refs}, "fits": {}}
        for name, f in p["fits"].items():
            fo = fold(name)
            rd["fits"][name] = {"train": list(fo.train), "held_out": fo.held_out, "params": f["params"],
                                "in_sample": (residuals(f["records"], fo.train)
                                              if set(fo.train) <= set(f["records"]) else None),
                                "out_of_sample": (residuals(f["records"], (fo.held_out,))
                                                  if fo.held_out else None),
                                "flown": _flown(f["records"])}
        full = rd["fits"].get("all")
        rd["lowers_every_table"] = (bool(full and default_before
                                         and improves_every_table(full["in_sample"], default_before)))
        rd["is_default"] = _is_default(label, full["params"]) if full else False
        sec["readings"].append(rd)
    sec["default_before"] = default_before
    sec["paper_ke_gap_J"] = ke_gap_j({r: {"KE_max_J": published.table4(r)["KE_max_smc_pd_J"]} for r in refs})
    sec["paper_step_KE_max_J"] = float(published.table4("step")["KE_max_smc_pd_J"])
    sec["qualifies"] = [r["label"] for r in sec["readings"] if r["lowers_every_table"]]
    sec["default_is_calibrated"] = any(r["is_default"] for r in sec["readings"])
    return sec


def _params_of(settings: Mapping) -> dict:
    """The values of :data:`PARAMS`' keys in SmcPd keywords ``settings`` (SmcPd's default where
    ``settings`` leaves one out)."""
    from hiform.control.smc_pd import SmcPd

    d = SmcPd()
    out = {}
    for p in PARAMS:
        _, name, idx = p["key"].split(".")
        out[p["key"]] = float(settings.get(name, getattr(d, name))[int(idx)])
    return out


def _is_default(label: str, params: Mapping[str, float]) -> bool:
    """Whether SmcPd()'s settings equal reading ``label`` with ``params`` (to 1e-9 relative)."""
    from hiform.control.smc_pd import SmcPd

    d = SmcPd()
    for k, v in settings_with(label, params).items():
        mine = getattr(d, k)
        if isinstance(v, str) or isinstance(mine, str):
            if v != mine:
                return False
        elif not np.allclose(np.asarray(mine, float), np.asarray(v, float), rtol=1e-9, atol=0.0):
            return False
    return True
