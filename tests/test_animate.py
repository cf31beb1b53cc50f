"""Animations (hiform.report.animate): frame count and size, drones at their recorded positions in
the frames read back from the file, the close-pair highlight in exactly the frames where a pair is
closer than the safety distance, the camera, events, and the command line."""

from __future__ import annotations

import imageio.v3 as iio  # the test extra's: frames are read back as a viewer would
import numpy as np
import pytest

from hiform import simulate
from hiform.cli import main
from hiform.metrics.distances import SAFETY_DISTANCE_M
from hiform.report.animate import Animation, AnimationError, animate, auto_speed, parse_window
from hiform.result import ExitStatus, SimResult


@pytest.fixture(scope="module")
def step():
    """The paper's step run, LQR-I, 25 s."""
    return simulate(controller="lqr-i", reference="step")


def _read(path):
    plugin = "FFMPEG" if str(path).endswith(".mp4") else "pillow"
    frames = iio.imread(path, index=None, plugin=plugin)
    return frames[..., :3]


def _hex_rgb(color: str) -> np.ndarray:
    return np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)


def _check_drones_at(anim: Animation, frames: np.ndarray, k: int, *, tol_rgb: float,
                     tol_px: float) -> int:
    """For every drone drawn well apart from the others in frame ``k``, the pixels of its level
    colour around its projected position are centred on it; returns how many were checked."""
    pos = anim.positions(k)
    pix = anim.project(k, pos)
    colors = anim.drone_colors()
    img = frames[k].astype(float)
    h, w = img.shape[:2]
    rows, cols = np.mgrid[0:h, 0:w]
    checked = 0
    for i in range(pos.shape[0]):
        others = np.delete(pix, i, axis=0)
        if others.size and np.min(np.linalg.norm(others - pix[i], axis=1)) < 10:
            continue  # overlapping drones: their pixels are shared
        c, r = pix[i]
        assert 0 <= c < w and 0 <= r < h, f"drone {i} outside the frame in frame {k}"
        near = (cols + 0.5 - c) ** 2 + (rows + 0.5 - r) ** 2 <= 5.0 ** 2
        match = near & (np.max(np.abs(img - _hex_rgb(colors[i])), axis=-1) <= tol_rgb)
        assert match.sum() >= 6, f"frame {k}: drone {i} not drawn at ({c:.1f}, {r:.1f})"
        centroid = np.array([cols[match].mean() + 0.5, rows[match].mean() + 0.5])
        assert np.linalg.norm(centroid - pix[i]) <= tol_px, (k, i, centroid, pix[i])
        checked += 1
    return checked


def test_step_mp4_has_the_expected_frames_size_and_positions(step, tmp_path):
    out = animate(step, tmp_path / "step.mp4", fps=1.2, size_px=(640, 480))
    assert out.speed == 1.0 and out.window_s == (0.0, 25.0)
    assert out.n_frames == 31  # round(25 s * 1.2 fps / 1x) + 1: both ends drawn
    frames = _read(out.path)
    assert frames.shape == (31, 480, 640, 3)
    anim = Animation(step, fps=1.2, size_px=(640, 480), even_size=True)
    for k in (0, 15, 30):
        assert _check_drones_at(anim, frames, k, tol_rgb=60, tol_px=1.5) >= 3


@pytest.mark.parametrize("view", ["3d", "top", "side"])
def test_step_gif_frames_show_the_recorded_positions(step, tmp_path, view):
    out = animate(step, tmp_path / "step.gif", fps=1, size_px=(640, 480), view=view,
                  window_s="0:12")
    frames = _read(out.path)
    assert frames.shape == (13, 480, 640, 3) and out.n_frames == 13
    anim = Animation(step, fps=1, size_px=(640, 480), view=view, window_s=(0, 12))
    np.testing.assert_array_equal(anim.samples[0], np.arange(0, 1201, 100))
    for k in (0, 6, 12):
        assert _check_drones_at(anim, frames, k, tol_rgb=8, tol_px=0.75) >= 3


def test_two_results_side_by_side(step, tmp_path):
    smc = simulate(controller="lqr-i", reference="step", duration_s=4.0)  # a shorter run
    out = animate([step, smc], tmp_path / "two.gif", fps=1, size_px=(640, 240), window_s=(0, 6))
    frames = _read(out.path)
    assert frames.shape == (7, 240, 640, 3)
    anim = Animation([step, smc], fps=1, size_px=(640, 240), window_s=(0, 6))
    # the shorter run stays at its last sample after its end
    assert anim.samples[1][-1] == smc.t.size - 1 and anim.samples[0][-1] == 600
    left = anim.project(3, anim.positions(3, 0), panel=0)[:, 0]
    right = anim.project(3, anim.positions(3, 1), panel=1)[:, 0]
    assert left.max() < 320 <= right.min()


def _crossing_result() -> SimResult:
    """Three drones: b passes a at 0.25 m to the side, closest at t = 2 s, so that they are closer
    than 0.5 m for |t - 2| < 0.431 s (samples 1.6 ... 2.4 s)."""
    t = np.round(np.arange(41) * 0.1, 10)
    pos = np.zeros((t.size, 3, 3))
    pos[:, 0] = [0.0, 0.0, 5.0]
    pos[:, 1] = [-2.0, 3.0, 5.0]
    pos[:, 2, 0] = -4.0 + t
    pos[:, 2, 1] = 3.25
    pos[:, 2, 2] = 5.0 + 0.1 * (t - 2.0)
    x = np.zeros((t.size, 3, 12))
    x[..., 9:12] = pos
    return SimResult(t=t, x=x, u=np.zeros((t.size, 3, 4)), setpoint=pos.copy(),
                     names=("L", "a", "b"), leader=np.array([-1, 0, 0]), level=np.array([1, 2, 2]),
                     offset_m=np.array([[0, 0, 0], [-2, 3, 0], [-2, 3.25, 0]], dtype=float),
                     mass_kg=np.full(3, 0.8), g=9.81, status=ExitStatus.SUCCESS, message="made up",
                     settings={"controller": "test", "reference": "crossing"})


@pytest.mark.parametrize("view", ["3d", "top"])
def test_close_pair_highlight_in_exactly_the_close_frames(tmp_path, view):
    res = _crossing_result()
    out = animate(res, tmp_path / "cross.gif", fps=10, size_px=(320, 240), view=view)
    frames = _read(out.path)
    assert frames.shape[0] == out.n_frames == 41
    p = res.pos_w
    d = np.min([np.linalg.norm(p[:, i] - p[:, j], axis=-1) for i, j in ((0, 1), (0, 2), (1, 2))],
               axis=0)
    expected = d < SAFETY_DISTANCE_M
    assert expected.sum() == 9 and expected[16:25].all()
    anim = Animation(res, fps=10, size_px=(320, 240), view=view)
    anim.render(0)
    f = frames[:, :anim.legend_top_px].astype(int)  # the legend's own red sample left out
    red = (f[..., 0] > 220) & (f[..., 1] < 50) & (f[..., 2] < 50)
    shown = red.sum(axis=(1, 2)) > 20
    np.testing.assert_array_equal(shown, expected)
    assert anim.close_pair(20)[:2] == (1, 2) and anim.close_pair(10) is None


def test_the_camera_keeps_every_drone_in_view():
    for reference, fps in (("step", 4), ("spiral", 1)):
        res = simulate(controller="lqr-i", reference=reference)
        for view in ("3d", "top", "side"):
            anim = Animation(res, fps=fps, view=view)
            for k in range(anim.n_frames):
                lo, hi = anim.view_limits(k)
                p = anim.positions(k)
                v = {"3d": p * [1, -1, 1], "top": p[:, :2] * [1, -1], "side": p[:, [0, 2]]}[view]
                assert np.all(v >= lo) and np.all(v <= hi), (reference, view, k)


def test_auto_speed_and_frame_count():
    assert auto_speed(25.0) == 1.0 and auto_speed(150.0) == 5.0 and auto_speed(250.0) == 10.0
    res = simulate(controller="lqr-i", reference="spiral", duration_s=250.0, dt_s=0.05)
    anim = Animation(res)  # 30 fps, auto
    assert anim.speed == 10.0 and anim.n_frames == 751 and abs(anim.movie_duration_s - 25.0) < 0.1
    assert Animation(res, speed=2.0, fps=10, window_s=(100, 110)).n_frames == 51


def test_reattachment_and_failure_are_drawn(tmp_path):
    """As networked control records them: f8-like re-attachment events by name, the failure time
    and the final status of each drone."""
    import dataclasses

    res = dataclasses.replace(
        _crossing_result(), events=({"time_s": 1.0, "drone": "b", "old_leader": "L", "new_leader": "a"},),
        drone_status=("ok", "crashed", "ok"), failed_at_s=np.array([np.inf, 3.0, np.inf]))
    out = animate(res, tmp_path / "net.gif", fps=5, size_px=(320, 240), view="top")
    frames = _read(out.path).astype(float)
    assert frames.shape[0] == out.n_frames == 21
    anim = Animation(res, fps=5, size_px=(320, 240), view="top")
    assert list(anim.leaders(4)) == [-1, 0, 0] and list(anim.leaders(5)) == [-1, 0, 1]
    assert not anim.failed(14).any() and list(anim.failed(15)) == [False, True, False]
    magenta = _hex_rgb("#d000d0")
    ringed = [(np.max(np.abs(img - magenta), axis=-1) < 30).sum() > 10 for img in frames]
    # ringed for 2 s of movie (1x: 2 s of flight) after the re-attachment at 1.0 s
    assert ringed == [1.0 <= t <= 3.0 + 1e-9 for t in anim.frame_times_s]
    a_color = _hex_rgb(anim.drone_colors()[1])
    for k in (12, 17):  # drone a drawn before its failure at 3 s, a grey cross after
        c, r = anim.project(k, anim.positions(k)[1:2])[0]
        patch = frames[k, int(r) - 2:int(r) + 3, int(c) - 2:int(c) + 3]
        assert (np.max(np.abs(patch - a_color), axis=-1) < 10).any() == (k == 12)


def test_bad_input_is_one_error(step, tmp_path):
    with pytest.raises(AnimationError, match="unknown movie format"):
        animate(step, tmp_path / "x.avi")
    with pytest.raises(AnimationError, match="inside the results"):
        animate(step, tmp_path / "x.gif", window_s=(10, 40))
    with pytest.raises(AnimationError, match="no such result"):
        animate(tmp_path / "missing.npz", tmp_path / "x.gif")
    with pytest.raises(AnimationError, match="one or two"):
        Animation([step, step, step])
    with pytest.raises(AnimationError):
        parse_window("5")
    assert parse_window("3:") == (3.0, None)


def test_cli_run_animate_and_animate_two(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["run", "--duration", "1", "--out", str(run_dir), "--animate",
                 str(tmp_path / "run.gif")]) == 3  # a 1 s run ends unsettled
    assert "wrote" in capsys.readouterr().out and (tmp_path / "run.gif").stat().st_size > 0
    movie = tmp_path / "two.mp4"
    assert main(["animate", str(run_dir), str(run_dir / "result.npz"), "--out", str(movie),
                 "--fps", "5", "--size", "320x160", "--view", "side", "--no-progress"]) == 0
    assert "6 frames, 320x160" in capsys.readouterr().out
    assert _read(movie).shape == (6, 160, 320, 3)


@pytest.mark.parametrize("args, message", [
    (["--out", "x.avi"], "unknown movie format"),
    (["--out", "x.gif", "--window", "1:99"], "--window"),
    (["--out", "x.gif", "--window", "a:b"], "--window"),
    (["--out", "x.gif", "--speed", "fast"], "--speed"),
    (["--out", "x.gif", "--size", "10x10"], "--size"),
    (["--out", "x.gif", "--trail", "-1"], "--trail"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys, monkeypatch, step, args, message):
    monkeypatch.chdir(tmp_path)
    step.save(tmp_path / "result.npz")
    assert main(["animate", "result.npz", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("hiform") and message in err
    assert not list(tmp_path.glob("*.gif")) and not list(tmp_path.glob(".*part*"))


def test_cli_run_refuses_a_bad_movie_name_before_flying(capsys):
    assert main(["run", "--duration", "1", "--animate", "run.avi"]) == 2
    captured = capsys.readouterr()
    assert "unknown movie format" in captured.err and captured.out == ""


def test_a_diverged_run_is_drawn_until_it_ends(tmp_path):
    base = _crossing_result()
    x = base.x[:25].copy()
    x[-1, 2, 9:12] = [np.inf, np.nan, 1e3]  # the sample at which the run blew up
    import dataclasses

    res = dataclasses.replace(base, t=base.t[:25], x=x, setpoint=base.setpoint[:25],
                              status=ExitStatus.DIVERGED, message="drone b diverged")
    anim = Animation([base, res], fps=5, size_px=(480, 200), view="top")
    assert all(np.isfinite(np.concatenate(anim.view_limits(k))).all() for k in range(anim.n_frames))
    assert animate([base, res], tmp_path / "d.gif", fps=5, size_px=(480, 200)).n_frames == 21


def test_the_paper_spiral_highlights_its_close_pair():
    """The paper's spiral comes within 3.3 cm with LQR-I (f7-f9, README): its frames there say so;
    the step keeps every pair at least 0.68 m apart and is never highlighted."""
    from hiform.metrics import min_separation

    spiral = simulate(controller="lqr-i", reference="spiral")
    closest = min_separation(spiral)
    anim = Animation(spiral, fps=1, window_s=(closest.time_s - 5, closest.time_s + 5), speed=1)
    k = int(np.argmin(np.abs(anim.frame_times_s - closest.time_s)))
    i, j, d = anim.close_pair(k)
    assert f"{spiral.names[i]}-{spiral.names[j]}" == closest.pair == "f7-f9" and d < 0.05
    step = simulate(controller="lqr-i", reference="step")
    anim = Animation(step, fps=2)
    assert all(anim.close_pair(k) is None for k in range(anim.n_frames))


def test_a_motor_off_fall_is_labelled_motor_off_then_crashed():
    """A motor-off drone falls and then hits the ground: the note says motor-off at t1 and, from
    its impact on, crashed at t2 (not "crashed" at the fault's time)."""
    from hiform import simulate

    r = simulate(None, "smc-pd", "step", 13.0, control_rate_hz=100, ground=True, faults=["f2@10:motor-off"])
    i2 = r.names.index("f2")
    t2 = float(r.crashed_at_s[i2])
    assert 10.0 < t2 < 13.0 and r.drone_status[i2] == "motor-off"
    anim = Animation(r, fps=5, size_px=(320, 240), view="top")
    notes = {}
    for k, tk in enumerate(anim.frame_times_s):
        anim.render(k)
        notes[tk] = anim._art[0]["note"].get_text()
    falling = [n for tk, n in notes.items() if 10.0 <= tk < t2]
    landed = [n for tk, n in notes.items() if tk >= t2 + 1e-9]
    assert falling and all("f2 motor-off at 10.00 s" in n and "crashed" not in n for n in falling)
    assert landed and all(f"f2 motor-off at 10.00 s, crashed at {t2:.2f} s" in n for n in landed)
    anim.close()
