"""Report building blocks: comparison records, Markdown tables, figures with labelled axes."""

import math

import numpy as np
import pytest

from hiform.report import figures as F
from hiform.report import tables as tb
from hiform.report.markdown import md_table
from hiform.simulation import simulate

F.use_agg()


@pytest.fixture(scope="module")
def runs():
    """Short flights of both controllers (3 s is enough for every panel to have data)."""
    return {"lqr-i": simulate(controller="lqr-i", reference="step", duration_s=3.0),
            "smc-pd": simulate(controller="smc-pd", reference="step", duration_s=3.0)}


def test_compare_by_hand():
    rec = tb.compare(2.0, 2.5)
    assert rec == {"paper": 2.0, "ours": 2.5, "dev": 0.5, "dev_pct": 25.0, "unreliable": False}
    assert tb.compare(-4.0, -3.0)["dev_pct"] == pytest.approx(25.0, rel=0, abs=1e-12)
    missing = tb.compare(1.0, None, unreliable=True)
    assert missing["dev"] is None and missing["dev_pct"] is None and missing["unreliable"]
    assert tb.compare(1.0, math.nan)["ours"] is None


def test_table4_indices_from_our_numbers_only():
    ours = {"step": {"lqr-i": {"KE_max_J": 40.0, "t_PE_s": 8.0},
                     "smc-pd": {"KE_max_J": 60.0, "t_PE_s": 4.0}}}
    t4 = tb.table4_comparison(ours)
    assert t4["step"]["E_KE_pct"]["ours"] == pytest.approx(-20.0, rel=0, abs=1e-12)
    assert t4["step"]["E_PE_pct"]["ours"] == pytest.approx(50.0, rel=0, abs=1e-12)
    assert t4["step"]["E_KE_pct"]["paper"] == -14.5638
    assert t4["eight"]["E_KE_pct"]["ours"] is None  # not run: no index


def test_distance_comparison_marks_unreliable_pairs_and_summarises():
    d = {"L-f1": 0.8034, "f4-f8": 1.5527}
    table = tb.distance_comparison("step", None, {"lqr-i": d, "smc-pd": None})
    assert table["f4-f8"]["lqr-i"]["unreliable"] and not table["L-f1"]["lqr-i"]["unreliable"]
    s = tb.distance_summary(table, "lqr-i")
    assert s["n_pairs"] == 1 and s["worst_pair"] == "L-f1"
    assert s["worst_abs_dev_m"] == pytest.approx(1e-4, rel=0, abs=1e-12)
    assert tb.distance_summary(table, "smc-pd") is None


def test_cost_comparison_keys_follow_table8():
    per_level = {"step": {"lqr-i": {1: {"from_e": 1.0, "from_x": 2.0, "from_u": 3.0, "total": 6.0}}}}
    t8 = tb.cost_comparison(per_level)
    assert t8["step"]["lqr-i"]["L"]["from_e"]["paper"] == 1.37e6
    assert t8["step"]["lqr-i"]["L"]["total"]["ours"] == 6.0
    assert t8["spiral"]["smc-pd"]["L"]["total"]["unreliable"]
    totals = tb.cost_totals_comparison({"step": {"lqr-i": 3.3e7}})
    assert totals["step"]["lqr-i"]["dev_pct"] == pytest.approx(100 * (3.3e7 - 3.29e7) / 3.29e7)


def test_md_table():
    assert md_table(["a", "b"], [[1, 2]]) == "| a | b |\n|---|---|\n| 1 | 2 |"


def _check_png(fig, path):
    for ax in fig.axes:
        assert ax.get_ylabel(), f"axes without a y label in {path.name}"
        # Panels sharing a time axis carry the label on the bottom one.
        assert any(a.get_xlabel() for a in ax.get_shared_x_axes().get_siblings(ax)), \
            f"axes without an x label in {path.name}"
        if hasattr(ax, "get_zlabel"):
            assert ax.get_zlabel()
    F.save(fig, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_figures_are_pngs_with_labelled_axes(runs, tmp_path):
    from hiform import metrics

    errors = {"step": {c: dict(zip(r.names, metrics.mean_tracking_error(r))) for c, r in runs.items()}}
    figs = {
        "tracking": F.fig_tracking_3d(runs, "step"),
        "mean_error": F.fig_mean_error(errors),
        "controls": F.fig_step_controls(runs),
        "positions": F.fig_step_positions(runs),
        "sliding": F.fig_sliding_surfaces(runs["smc-pd"]),
        "energy": F.fig_energies({"step": runs}),
        "robustness": F.fig_robustness(runs, "disturbance", nominal=runs,
                                       onsets_s={1: 1.0, 2: 2.0}),
        "single": F.plot_trajectories_3d(runs["lqr-i"]).figure,
    }
    for name, fig in figs.items():
        _check_png(fig, tmp_path / f"{name}.png")


def test_figures_draw_a_single_controller(runs, tmp_path):
    _check_png(F.fig_step_controls({"lqr-i": runs["lqr-i"]}), tmp_path / "one.png")
    with pytest.raises(ValueError, match="no run"):
        F.fig_step_positions({})
    with pytest.raises(ValueError, match="sliding"):
        F.fig_sliding_surfaces(runs["lqr-i"])


def test_robustness_analysis_by_hand(runs):
    from hiform.paper.reproduce import analyse_robustness

    res = runs["lqr-i"]
    rob = analyse_robustness(res, res, onset_by_level_s=(1.0, 2.0, 2.5, 2.5))
    rec = rob["per_drone"]["L"]
    z, zs = res.pos_w[-1, 0, 2], res.setpoint[-1, 0, 2]
    assert rec["final_error_pct"] == pytest.approx(100 * (z - zs) / zs, rel=1e-12)
    assert rec["deficit_vs_nominal_m"] == 0.0  # against itself
    after = res.t >= 1.0
    assert rec["drop_after_onset_m"] == pytest.approx(
        -np.min(res.pos_w[after, 0, 2] - res.setpoint[after, 0, 2]), rel=1e-12)
