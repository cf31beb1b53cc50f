"""Animations of formation flights: MP4 (through the ``imageio-ffmpeg`` wheel) or GIF (Pillow).

One or two saved results (:meth:`hiform.result.SimResult.save`, or a ``hiform run --out`` folder)
become one movie, two results side by side (e.g. LQR-I and SMC-PD on the same reference) with one
shared camera, so that the panels are drawn at the same place and scale. Each panel shows

* every drone as a point coloured by its level, and a thin link to its leader;
* a fading trail of each drone's last ``trail_s`` seconds of flight;
* the reference (the root's setpoint): its path dashed, its current point as ``+``;
* the closest pair ringed and joined in red, with its distance, in the frames where it is closer
  than :data:`hiform.metrics.distances.SAFETY_DISTANCE_M` (0.5 m);
* re-attachments and failures, when the result carries them (see *Events* below);

and the figure shows the flight time and the playback speed. The paper's world frame is
left-handed (x, y, z up; Eq. 5), so, as in :mod:`hiform.report.figures`, every view draws -y:
``"3d"`` plots (x, -y, z), ``"top"`` (x, -y), ``"side"`` (x, z). The camera follows the
formation: its centre is the moving average over one second of movie of the middle of the box
around every drone and the reference point, its half-width the moving average of the sliding
maximum of what each frame needs, so every drone is inside the axes in every frame (plus 15 %);
the scales of the axes are equal, unless the box is more than 10 times longer one way than
another over the movie (a 1,000-drone tree of ``hiform formation new`` is 700 m by 7 m): then
each axis is fitted on its own and the panel title says so, as ``formation show --plot`` does.

Frames are at ``n_frames = round((t1 - t0) * fps / speed) + 1`` equally spaced flight times from
``t0`` to ``t1`` (both drawn); each panel shows its result's recorded sample nearest to that time
(no interpolation: the frames show recorded states). A result that ends before the window (a run
that diverged) stays at its last sample, and its panel says when it ended.

``speed="auto"`` keeps real time for windows up to 30 s and otherwise takes the smallest of
2, 5, 10, 20, 50, ... times real time that brings the movie to at most 30 s (the paper's step at
1x: 25 s; the 8 curve at 5x: 30 s; the 250 s spiral at 10x: 25 s).

*Events* (networked control, :mod:`hiform.engine.sampled`): a result's ``events``, dicts with
``time_s``, ``drone``, ``old_leader`` and ``new_leader`` (names; None: the reference), re-attach
a drone from their time on: its link goes to its new leader (none when it follows the reference),
and it is ringed in magenta for two seconds of movie with a line of text. A drone whose
``failed_at_s`` has passed is drawn as a grey cross without links, named with its final
``drone_status`` (``crashed``, ``silent``, ``motor-off``). A result without them (a
continuous-time run, or a result saved before networked control) is drawn as above.

Large formations stay readable: above 50 drones the drones are small points, the links thin and
light, no names are written (names up to 12 drones), and a trail has at most 24 points, fewer when
the formation has over 2,000 drones (50,000 in all, but at least 10 a drone). The size of a
frame is ``size_px`` (default 800 x 600, 1280 x 600 for two panels; MP4 sizes are rounded up to
even numbers, as its yuv420p pixel format needs).

:func:`animate` is the entry point; :class:`Animation` draws single frames and exposes the
projection from world coordinates to pixels (:meth:`Animation.project`), which the tests use.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hiform.errors import ConfigError, finite_float, shown
from hiform.metrics.distances import SAFETY_DISTANCE_M

__all__ = ["View", "AnimationError", "AnimationOutput", "Animation", "animate", "auto_speed",
           "parse_window", "parse_speed", "parse_size", "load_result", "check_out_path",
           "describe", "FORMATS", "add_animate_parser", "cmd_animate"]


class View(enum.Enum):
    """What the camera looks at, in the paper's frame drawn with -y (module docstring)."""

    THREE_D = "3d"
    """(x, -y, z) in perspective."""
    TOP = "top"
    """(x, -y), seen from above."""
    SIDE = "side"
    """(x, z), seen from the side."""


FORMATS = {".mp4": "MP4 (H.264 through the imageio-ffmpeg wheel)", ".gif": "GIF (Pillow)"}
"""Output formats by file extension."""

AUTO_MAX_MOVIE_S = 30.0
"""``speed="auto"``: the longest movie [s] it aims for."""

HIGHLIGHT_COLOR = "#ff0000"
"""Colour of the close-pair highlight (nothing else in a frame is pure red)."""

EVENT_COLOR = "#d000d0"
"""Colour of re-attachment markers."""

_LEVEL_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                 "#bcbd22", "#7f7f7f", "#000080"]
"""Level colours for up to 10 levels: tab10 without its red, which is the highlight's."""

_DPI = 100
_TRAIL_POINTS = 24
_TRAIL_BANDS = 5
_TRAIL_VERTICES_MAX = 50_000
_MARGIN = 1.15
_MIN_HALF_M = 1.0
_ELONGATED = 10.0


class AnimationError(ConfigError):
    """Bad input to :func:`animate` or ``hiform animate``: a missing file, an unknown extension,
    a window outside the results, ..."""


@dataclass(frozen=True, slots=True, kw_only=True)
class AnimationOutput:
    """What :func:`animate` wrote.

    Attributes
    ----------
    path : Path
        The movie file.
    n_frames : int
        Frames written (a GIF player shows fewer when consecutive frames are identical: Pillow
        merges them and adds their durations).
    fps : float
        Frames per second of the movie.
    speed : float
        Flight seconds per movie second.
    size_px : tuple of int
        (width, height) of a frame [pixels].
    window_s : tuple of float
        Flight times of the first and the last frame [s].
    wall_time_s : float
        Time taken to render and write [s].
    """

    path: Path
    n_frames: int
    fps: float
    speed: float
    size_px: tuple[int, int]
    window_s: tuple[float, float]
    wall_time_s: float


# ================================================================ input checks
def check_out_path(path: str | Path) -> Path:
    """``path`` as a :class:`~pathlib.Path` if its extension is a known format (:data:`FORMATS`),
    else :class:`AnimationError`."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise AnimationError(f"--out {shown(str(path))}: unknown movie format {shown(path.suffix)}; "
                             f"use {' or '.join(FORMATS)}")
    return path


def parse_window(text: str | None) -> tuple[float | None, float | None] | None:
    """``"T0:T1"`` as ``(T0, T1)`` [s]; either side may be left empty (``"10:"``, ``":5"``).

    Examples
    --------
    >>> parse_window("2:7.5")
    (2.0, 7.5)
    >>> parse_window(":5")
    (None, 5.0)
    """
    if text is None:
        return None
    parts = str(text).split(":")
    if len(parts) != 2:
        raise AnimationError(f"--window {shown(text)}: expected T0:T1 in seconds, e.g. 0:10")
    out: list[float | None] = []
    for p in parts:
        p = p.strip()
        if not p:
            out.append(None)
            continue
        try:
            v = float(p)
        except ValueError:
            raise AnimationError(f"--window {shown(text)}: {shown(p)} is not a number") from None
        if not math.isfinite(v):
            raise AnimationError(f"--window {shown(text)}: {shown(p)} is not finite")
        out.append(v)
    if out[0] is not None and out[1] is not None and not out[0] < out[1]:
        raise AnimationError(f"--window {shown(text)}: T0 must be before T1")
    return out[0], out[1]


def parse_speed(text: str | float | None) -> float | None:
    """``"auto"`` (or None) as None, else a positive finite playback speed."""
    if text is None or (isinstance(text, str) and text.strip().lower() == "auto"):
        return None
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise AnimationError(f"--speed {shown(text)}: expected auto or a positive number") from None
    if not (math.isfinite(v) and v > 0):
        raise AnimationError(f"--speed {shown(text)}: must be a positive number")
    return v


def parse_size(text: str | Sequence[int] | None) -> tuple[int, int] | None:
    """``"WxH"`` (or a pair) as ``(width, height)`` pixels, each 64 to 4096."""
    if text is None:
        return None
    if isinstance(text, str):
        parts = text.lower().split("x")
        try:
            w, h = (int(p) for p in parts)
        except ValueError:
            raise AnimationError(f"--size {shown(text)}: expected WIDTHxHEIGHT, e.g. 800x600") from None
    else:
        w, h = (int(v) for v in text)
    if not (64 <= w <= 4096 and 64 <= h <= 4096):
        raise AnimationError(f"--size {shown(text)}: width and height must be 64 to 4096 pixels")
    return w, h


def auto_speed(duration_s: float, max_movie_s: float = AUTO_MAX_MOVIE_S) -> float:
    """Playback speed of ``speed="auto"``: 1 for up to ``max_movie_s`` of flight, else the
    smallest of 2, 5, 10, 20, 50, ... that makes the movie at most ``max_movie_s`` long.

    Examples
    --------
    >>> auto_speed(25.0), auto_speed(150.0), auto_speed(250.0), auto_speed(3000.0)
    (1.0, 5.0, 10.0, 100.0)
    """
    if duration_s <= max_movie_s:
        return 1.0
    decade = 1.0
    while True:
        for m in (1.0, 2.0, 5.0):
            s = m * decade
            if s > 1.0 and duration_s / s <= max_movie_s * (1 + 1e-9):
                return s
        decade *= 10.0


def load_result(source):
    """A :class:`~hiform.result.SimResult` from itself, a ``.npz`` file, or a folder holding
    ``result.npz`` (``hiform run --out DIR``)."""
    from hiform.result import SimResult

    if not isinstance(source, (str, Path)):
        if not hasattr(source, "pos_w"):
            raise AnimationError(f"not a result: {shown(source)}")
        return source
    path = Path(source)
    if path.is_dir():
        path = path / "result.npz"
    if not path.is_file():
        raise AnimationError(f"{source}: no such result file (give a result.npz or the folder "
                             f"`hiform run --out` wrote)")
    try:
        return SimResult.load(path)
    except (OSError, ValueError, KeyError) as exc:
        raise AnimationError(f"{path}: not a hiform result ({type(exc).__name__}: "
                             f"{shown(str(exc), 80)})") from None


# ================================================================ events and status
def _drone_index(result, who) -> int | None:
    if who is None:
        return None
    if isinstance(who, str):
        try:
            return result.names.index(who)
        except ValueError:
            return None
    try:
        i = int(who)
    except (TypeError, ValueError):
        return None
    return i if 0 <= i < result.n_drones else None


def _events(result) -> list[dict]:
    """The result's re-attachments, normalised: ``time_s``, ``drone``, ``old``, ``new`` (indices;
    None: the reference); events that name no known drone are left out."""
    out = []
    for e in getattr(result, "events", None) or ():
        if not isinstance(e, dict):
            continue
        t = e.get("time_s")
        d = _drone_index(result, e.get("drone"))
        if t is None or d is None:
            continue
        out.append({"time_s": float(t), "drone": d, "old": _drone_index(result, e.get("old_leader")),
                    "new": _drone_index(result, e.get("new_leader"))})
    return sorted(out, key=lambda e: e["time_s"])


def _failed_mask(result) -> np.ndarray | None:
    """(T, N) bool: the drone had failed at that sample (``t >= failed_at_s``, as
    ``SimResult.live_mask`` counts it); None when no drone failed or the result does not say."""
    fail_t = getattr(result, "failed_at_s", None)
    if fail_t is None:
        return None
    fail_t = np.asarray(fail_t, dtype=float)
    if fail_t.shape != (result.n_drones,) or not np.isfinite(fail_t).any():
        return None
    return result.t[:, None] >= fail_t[None, :] - 1e-9


def _failure_words(result) -> list[str]:
    """Per drone, the word for its failure: its final ``drone_status`` (``crashed``, ``silent``,
    ``motor-off``) when the result has one, else ``failed``."""
    status = getattr(result, "drone_status", None)
    if status is None or len(status) != result.n_drones:
        return ["failed"] * result.n_drones
    return [str(w) if str(w) != "ok" else "failed" for w in status]


# ================================================================ the animation
def _nearest_samples(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(t, times), 1, max(t.size - 1, 1))
    if t.size == 1:
        return np.zeros(times.size, dtype=int)
    left = t[k - 1]
    choose_left = (times - left) <= (t[k] - times)
    return np.where(choose_left, k - 1, k).astype(int)


def _view_coords(p: np.ndarray, view: View) -> np.ndarray:
    """World positions (..., 3) to the view's data coordinates: (x, -y, z), (x, -y) or (x, z);
    non-finite values (a diverged run's last sample) become NaN, which is not drawn."""
    if view is View.THREE_D:
        v = np.stack([p[..., 0], -p[..., 1], p[..., 2]], axis=-1)
    elif view is View.TOP:
        v = np.stack([p[..., 0], -p[..., 1]], axis=-1)
    else:
        v = np.stack([p[..., 0], p[..., 2]], axis=-1)
    return np.where(np.isfinite(v), v, np.nan)


def _closest_pair(p: np.ndarray) -> tuple[int, int, float]:
    """Closest pair (i < j) of the points ``p`` (N, 3) and their distance."""
    n = p.shape[0]
    p = np.where(np.isfinite(p), p, 1e300)  # a blown-up drone is nobody's neighbour
    if n <= 64:
        with np.errstate(over="ignore", invalid="ignore"):
            d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
        d[~np.isfinite(d)] = np.inf
        d[np.diag_indices(n)] = np.inf
        k = int(np.argmin(d))
        i, j = divmod(k, n)
        return min(i, j), max(i, j), float(d[i, j])
    from scipy.spatial import cKDTree

    dist, nbr = cKDTree(p).query(p, k=2)
    i = int(np.argmin(dist[:, 1]))
    j = int(nbr[i, 1])
    return min(i, j), max(i, j), float(dist[i, 1])


def _polylines(pts: np.ndarray) -> np.ndarray:
    """Points (P, M, D) of M polylines as one (M * (P + 1), D) array, NaN rows between them."""
    P, M, D = pts.shape
    out = np.full((M, P + 1, D), np.nan)
    out[:, :P] = pts.transpose(1, 0, 2)
    return out.reshape(-1, D)


def _moving(a: np.ndarray, width: int, how: str) -> np.ndarray:
    """Centred moving mean / max / min along axis 0, edges repeated."""
    from scipy import ndimage

    width = max(1, int(width))
    if how == "mean":
        return ndimage.uniform_filter1d(a, width, axis=0, mode="nearest")
    if how == "max":
        return ndimage.maximum_filter1d(a, width, axis=0, mode="nearest")
    return ndimage.minimum_filter1d(a, width, axis=0, mode="nearest")


class Animation:
    """The frames of an animation of one or two results, drawn one at a time with Matplotlib.

    Parameters
    ----------
    results : SimResult, path, or a sequence of one or two of them
        The flights (a path is a ``.npz`` written by :meth:`SimResult.save` or a folder holding
        ``result.npz``).
    fps : float
        Frames per second of the movie (default 30).
    speed : float or "auto" or None
        Flight seconds per movie second; ``"auto"``/None: :func:`auto_speed`.
    trail_s : float, optional
        Length of the fading trails [s of flight]; default 2 s of movie (``2 * speed``); 0: none.
    view : View or str
        ``"3d"`` (default), ``"top"`` or ``"side"``.
    window_s : (float or None, float or None), optional
        Flight times of the first and last frames [s]; default: from the earliest start to the
        latest end of the results. Must lie inside that span.
    size_px : (int, int), optional
        Frame (width, height) [pixels]; default 800 x 600 for one panel, 1280 x 600 for two.
    titles : sequence of str, optional
        Panel titles; default "controller, reference, case" from each result's settings.
    even_size : bool
        Round the size up to even numbers (MP4's yuv420p needs them).

    Attributes
    ----------
    frame_times_s : ndarray, shape (F,)
        Flight time of each frame [s].
    samples : list of ndarray of int, shape (F,)
        Per panel, the index into that result's ``t`` that each frame shows.
    size_px : tuple of int
        (width, height) [pixels].
    equal_scales : bool
        Whether the axes have equal scales (module docstring).
    legend_top_px : int
        First pixel row of the legend strip at the bottom of a frame (set by the first
        :meth:`render`): the legend draws a sample of every colour, the highlight's red included.
    """

    def __init__(self, results, *, fps: float = 30.0, speed: float | str | None = None,
                 trail_s: float | None = None, view: View | str = View.THREE_D,
                 window_s: tuple[float | None, float | None] | None = None,
                 size_px: tuple[int, int] | None = None, titles: Sequence[str] | None = None,
                 even_size: bool = False):
        if isinstance(results, (str, Path)) or hasattr(results, "pos_w"):
            results = [results]
        results = [load_result(r) for r in results]
        if not 1 <= len(results) <= 2:
            raise AnimationError(f"animate takes one or two results, got {len(results)}")
        for r in results:
            if r.t.size < 1 or r.n_drones < 1:
                raise AnimationError("a result without samples or drones cannot be animated")
        self.results = results
        try:
            self.view = View(view)
        except ValueError:
            raise AnimationError(f"--view {shown(view)}: use one of "
                                 f"{', '.join(v.value for v in View)}") from None
        fps = float(fps)
        if not (math.isfinite(fps) and 0 < fps <= 120):
            raise AnimationError(f"--fps {shown(fps)}: must be a number of frames per second in (0, 120]")
        self.fps = fps
        start = min(float(r.t[0]) for r in results)
        end = max(float(r.t[-1]) for r in results)
        t0, t1 = window_s if window_s is not None else (None, None)
        t0 = start if t0 is None else float(t0)
        t1 = end if t1 is None else float(t1)
        tol = 1e-9 * max(1.0, abs(end))
        if not (start - tol <= t0 < t1 <= end + tol):
            raise AnimationError(f"--window {t0:g}:{t1:g}: must lie inside the results' "
                                 f"{start:g} to {end:g} s, with T0 < T1")
        self.window_s = (t0, t1)
        spd = parse_speed(speed)
        self.speed = auto_speed(t1 - t0) if spd is None else spd
        self.trail_s = 2.0 * self.speed if trail_s is None else float(trail_s)
        if not (math.isfinite(self.trail_s) and self.trail_s >= 0):
            raise AnimationError(f"--trail {shown(trail_s)}: must be a number of seconds >= 0")
        n_frames = int(round((t1 - t0) * fps / self.speed)) + 1
        if n_frames > 200_000:
            raise AnimationError(f"{n_frames} frames asked for ({t1 - t0:g} s at {self.speed:g}x, "
                                 f"{fps:g} fps); raise --speed or lower --fps")
        self.frame_times_s = np.linspace(t0, t1, max(n_frames, 2)) if n_frames > 1 else np.array([t0])
        self.samples = [_nearest_samples(r.t, self.frame_times_s) for r in results]
        size = parse_size(size_px) or ((800, 600) if len(results) == 1 else (1280, 600))
        if even_size:
            size = (size[0] + size[0] % 2, size[1] + size[1] % 2)
        self.size_px = size
        if titles is None:
            titles = [", ".join(str(r.settings.get(k)) for k in ("controller", "reference", "case")
                                if r.settings.get(k) is not None) for r in results]
        self.titles = list(titles)
        self._level_colors = self._colors(max(int(np.max(r.level)) for r in results))
        self._events = [_events(r) for r in results]
        self._failed = [_failed_mask(r) for r in results]
        self._failure_words = [_failure_words(r) for r in results]
        self._roots = [int(np.flatnonzero(np.asarray(r.leader) < 0)[0])
                       if np.any(np.asarray(r.leader) < 0) else 0 for r in results]
        self._camera = self._plan_camera()
        self._fig = None
        self._current: int | None = None

    # ------------------------------------------------------------ derived per frame
    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.frame_times_s.size)

    @property
    def movie_duration_s(self) -> float:
        """Length of the movie [s]."""
        return self.n_frames / self.fps

    def positions(self, k: int, panel: int = 0) -> np.ndarray:
        """World positions (N, 3) [m] that frame ``k`` shows in ``panel``."""
        return self.results[panel].pos_w[self.samples[panel][k]]

    def close_pair(self, k: int, panel: int = 0) -> tuple[int, int, float] | None:
        """``(i, j, distance_m)`` of the closest pair in frame ``k`` of ``panel`` when it is
        closer than :data:`SAFETY_DISTANCE_M`, else None (also for a single drone)."""
        p = self.positions(k, panel)
        if p.shape[0] < 2:
            return None
        i, j, d = _closest_pair(p)
        return (i, j, d) if d < SAFETY_DISTANCE_M else None

    def leaders(self, k: int, panel: int = 0) -> np.ndarray:
        """Leader index of every drone (-1: none) in frame ``k`` of ``panel``: the result's
        ``leader``, changed by the re-attachment events up to the frame's sample."""
        r = self.results[panel]
        t_s = float(r.t[self.samples[panel][k]])
        leader = np.asarray(r.leader, dtype=int).copy()
        for e in self._events[panel]:
            if e["time_s"] <= t_s:
                leader[e["drone"]] = -1 if e["new"] is None else e["new"]
        return leader

    def drone_colors(self, panel: int = 0) -> list[str]:
        """Colour ``"#rrggbb"`` of every drone of ``panel``: its level's."""
        return [self._level_colors[int(lv) - 1] for lv in self.results[panel].level]

    def failed(self, k: int, panel: int = 0) -> np.ndarray:
        """(N,) bool: the drones drawn as failed in frame ``k`` of ``panel``."""
        f = self._failed[panel]
        n = self.results[panel].n_drones
        return np.zeros(n, bool) if f is None else f[self.samples[panel][k]].copy()

    def view_limits(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The camera's box in frame ``k``: lower and upper limits (D,) of the view's data
        coordinates ((x, -y, z), (x, -y) or (x, z)) [m], the same for every panel; in the 2-D
        views the longer side is widened further to the axes' shape."""
        centre, half = self._camera
        return centre[k] - half[k], centre[k] + half[k]

    def _plan_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """Per frame, the centre (F, D) and half-widths (F, D) of the view's box (module docstring)."""
        import warnings

        los, his = [], []
        for r, s, root in zip(self.results, self.samples, self._roots):
            # (F, N + 1, D): the drones and the reference; a diverged run's non-finite samples left out
            p = _view_coords(np.concatenate([r.pos_w[s], r.setpoint[s, root][:, None]], axis=1),
                             self.view)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames: filled below
                los.append(np.nanmin(p, axis=1))
                his.append(np.nanmax(p, axis=1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, hi = np.nanmin(los, axis=0), np.nanmax(his, axis=0)
        lo = np.where(np.isnan(lo), np.nanmin(lo, axis=0) if np.isfinite(lo).any() else 0.0, lo)
        hi = np.where(np.isnan(hi), np.nanmax(hi, axis=0) if np.isfinite(hi).any() else 0.0, hi)
        w = max(1, int(round(self.fps)))
        centre = _moving((lo + hi) / 2, w, "mean")
        need = np.maximum(hi - centre, centre - lo)                     # (F, D)
        half = _moving(_moving(need, w, "max"), w, "mean")
        half = np.maximum(half * _MARGIN, _MIN_HALF_M)
        spread = half.max(axis=0)
        self.equal_scales = bool(spread.max() <= _ELONGATED * spread.min())
        if self.equal_scales and self.view is View.THREE_D:
            half = np.repeat(half.max(axis=1, keepdims=True), 3, axis=1)  # a cube
        return centre, half

    # ------------------------------------------------------------ drawing
    def _build(self) -> None:
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        w, h = self.size_px
        fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
        FigureCanvasAgg(fig)
        n_panels = len(self.results)
        self._fig, self._axes, self._art = fig, [], []
        three_d = self.view is View.THREE_D
        max_level = max(int(np.max(r.level)) for r in self.results)
        for p, r in enumerate(self.results):
            left = p / n_panels
            rect = ((left + 0.07 / n_panels, 0.15, 0.86 / n_panels, 0.72) if three_d
                    else (left + 0.11 / n_panels, 0.19, 0.84 / n_panels, 0.66))
            if three_d:
                ax = fig.add_axes(rect, projection="3d", computed_zorder=False)
                ax.set_box_aspect((1, 1, 1), zoom=1.1)
                ax.view_init(elev=22, azim=-60)
                ax.set_xlabel("x [m]", fontsize=8)
                ax.set_ylabel("-y [m]", fontsize=8)
                ax.set_zlabel("z [m]", fontsize=8)
            else:
                ax = fig.add_axes(rect)  # equal scales: _set_camera fits the limits to the box
                ax.set_xlabel("x [m]", fontsize=8)
                ax.set_ylabel("-y [m]" if self.view is View.TOP else "z [m]", fontsize=8)
                ax.grid(True, lw=0.3, color="0.85")
            ax.tick_params(labelsize=7)
            from matplotlib.ticker import MaxNLocator

            for axis in ([ax.xaxis, ax.yaxis, ax.zaxis] if three_d else [ax.xaxis, ax.yaxis]):
                axis.set_major_locator(MaxNLocator(5))
            title = self.titles[p] if p < len(self.titles) else ""
            if not self.equal_scales:
                title += "\n(axis scales unequal: the formation is elongated)"
            ax.set_title(title, fontsize=10 if self.equal_scales else 9)
            n = r.n_drones
            big = n > 50
            colors = np.array(self.drone_colors(p))
            art: dict[str, Any] = {"colors": colors, "big": big}
            # Links and trails are lines broken by NaNs: one line for all links, one per level and
            # age band for the trails (a line collection makes a path per segment: 20 times slower
            # for 1,000 drones).
            empty = [[], [], []] if three_d else [[], []]
            art["links"], = ax.plot(*empty, "-", color="0.75" if big else "0.55",
                                    lw=0.3 if big else 0.8, zorder=2)
            art["levels"] = sorted({int(lv) for lv in r.level})
            art["trails"] = {lv: [ax.plot(*empty, "-", color=self._level_colors[lv - 1],
                                          lw=0.4 if big else 1.2, zorder=1)[0]
                                  for _ in range(_TRAIL_BANDS)] for lv in art["levels"]}
            s0 = self.samples[p][0]
            ref_path = _view_coords(r.setpoint[self.samples[p], self._roots[p]], self.view)
            size = 3.0 if big else 30.0
            zero = _view_coords(r.pos_w[s0], self.view)
            scatter_kw = {"s": size, "c": colors, "linewidths": 0, "zorder": 5}
            if three_d:
                ax.plot(ref_path[:, 0], ref_path[:, 1], ref_path[:, 2], "k--", lw=0.7, zorder=0)
                art["drones"] = ax.scatter(zero[:, 0], zero[:, 1], zero[:, 2], depthshade=False,
                                           **scatter_kw)
                art["ref"], = ax.plot([], [], [], "k+", ms=9, mew=1.5, zorder=4)
                art["pair"], = ax.plot([], [], [], "-", color=HIGHLIGHT_COLOR, lw=1.5, zorder=7)
                art["rings"], = ax.plot([], [], [], "o", mfc="none", mec=HIGHLIGHT_COLOR, ms=11,
                                        mew=1.5, zorder=7)
                art["failed"], = ax.plot([], [], [], "x", color="0.45", ms=6, zorder=6)
                art["event"], = ax.plot([], [], [], "o", mfc="none", mec=EVENT_COLOR, ms=14,
                                        mew=1.5, zorder=7)
            else:
                ax.plot(ref_path[:, 0], ref_path[:, 1], "k--", lw=0.7, zorder=0)
                art["drones"] = ax.scatter(zero[:, 0], zero[:, 1], **scatter_kw)
                art["ref"], = ax.plot([], [], "k+", ms=9, mew=1.5, zorder=4)
                art["pair"], = ax.plot([], [], "-", color=HIGHLIGHT_COLOR, lw=1.5, zorder=7)
                art["rings"], = ax.plot([], [], "o", mfc="none", mec=HIGHLIGHT_COLOR, ms=11,
                                        mew=1.5, zorder=7)
                art["failed"], = ax.plot([], [], "x", color="0.45", ms=6, zorder=6)
                art["event"], = ax.plot([], [], "o", mfc="none", mec=EVENT_COLOR, ms=14, mew=1.5,
                                        zorder=7)
            art["labels"] = []
            if n <= 12:
                for i in range(n):
                    # below the drones (which stay whole), starting beside the point
                    name = "  " + r.names[i]
                    if three_d:
                        txt = ax.text(0, 0, 0, name, fontsize=7, color="0.25", zorder=4)
                    else:
                        txt = ax.text(0, 0, name, fontsize=7, color="0.25", zorder=4)
                    art["labels"].append(txt)
            art["close_text"] = fig.text(left + 0.5 / n_panels, 0.945, "", ha="center", va="top",
                                         fontsize=8, color=HIGHLIGHT_COLOR)
            art["note"] = ax.text2D(0.01, 0.99, "", transform=ax.transAxes, ha="left", va="top",
                                    fontsize=7, color="0.15", zorder=9,
                                    bbox={"fc": "white", "ec": "none", "alpha": 0.75, "pad": 1.5}) \
                if three_d else ax.text(0.01, 0.99, "", transform=ax.transAxes, ha="left", va="top",
                                        fontsize=7, color="0.15", zorder=9,
                                        bbox={"fc": "white", "ec": "none", "alpha": 0.75, "pad": 1.5})
            self._axes.append(ax)
            self._art.append(art)
        self._time_text = fig.text(0.5, 0.985, "", ha="center", va="top", fontsize=11)
        # The legend and the frame note do not change: drawn once, pasted into every frame
        # (drawing them took about a third of a frame's time).
        static = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
        FigureCanvasAgg(static)
        handles = self._legend_handles(max_level)
        ncol = min(len(handles), 8 if w >= 900 else 4)
        static.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7, frameon=False,
                      bbox_to_anchor=(0.5, 0.012), columnspacing=1.2, handletextpad=0.4)
        static.text(0.005, 0.003, "left-handed frame (Eq. 5): -y drawn", fontsize=6, color="0.4",
                    va="bottom")
        static.canvas.draw()
        overlay = np.asarray(static.canvas.buffer_rgba())[..., :3].copy()
        self._overlay_mask = np.any(overlay < 250, axis=-1)
        self._overlay = overlay[self._overlay_mask]
        self.legend_top_px = int(np.flatnonzero(self._overlay_mask.any(axis=1))[0])

    @staticmethod
    def _colors(max_level: int) -> list:
        if max_level <= len(_LEVEL_COLORS):
            return list(_LEVEL_COLORS[:max_level])
        from matplotlib import colormaps, colors

        cmap = colormaps["viridis"]
        return [colors.to_hex(cmap(i / max(max_level - 1, 1))) for i in range(max_level)]

    def _legend_handles(self, max_level: int) -> list:
        from matplotlib.lines import Line2D

        levels = list(range(1, max_level + 1))
        if len(levels) > 8:
            levels = levels[:3] + [None] + levels[-3:]
        h = []
        for lv in levels:
            if lv is None:
                h.append(Line2D([], [], ls="none", label="..."))
                continue
            h.append(Line2D([], [], ls="none", marker="o", ms=5, mew=0, color=self._level_colors[lv - 1],
                            label=f"level {lv}" + (" (root)" if lv == 1 else "")))
        h.append(Line2D([], [], ls="--", color="k", lw=0.7, marker="+", ms=7, label="reference"))
        h.append(Line2D([], [], ls="-", color=HIGHLIGHT_COLOR, lw=1.2, marker="o", mfc="none", ms=6,
                        label=f"closest pair < {SAFETY_DISTANCE_M:g} m"))
        return h

    def _set_camera(self, k: int) -> None:
        centre, half = self._camera
        c, hw = centre[k], half[k]
        for ax in self._axes:
            if self.view is View.THREE_D:
                ax.set_xlim(c[0] - hw[0], c[0] + hw[0])
                ax.set_ylim(c[1] - hw[1], c[1] + hw[1])
                ax.set_zlim(c[2] - hw[2], c[2] + hw[2])
            else:
                hx, hy = hw
                if self.equal_scales:
                    bbox = ax.get_position()
                    aspect = (bbox.width * self.size_px[0]) / (bbox.height * self.size_px[1])
                    hx = max(hw[0], hw[1] * aspect)
                    hy = hx / aspect
                ax.set_xlim(c[0] - hx, c[0] + hx)
                ax.set_ylim(c[1] - hy, c[1] + hy)

    def _update(self, k: int) -> None:
        if self._fig is None:
            self._build()
        if self._current == k:
            return
        three_d = self.view is View.THREE_D
        tk = float(self.frame_times_s[k])
        self._set_camera(k)
        for p, (r, art) in enumerate(zip(self.results, self._art)):
            s = int(self.samples[p][k])
            pos = r.pos_w[s]
            v = _view_coords(pos, self.view)
            failed = self.failed(k, p)
            ok = ~failed
            # drones and their links
            if three_d:
                art["drones"]._offsets3d = (v[ok, 0], v[ok, 1], v[ok, 2])
            else:
                art["drones"].set_offsets(v[ok])
            art["drones"].set_facecolors(art["colors"][ok])
            leader = self.leaders(k, p)
            fol = np.flatnonzero((leader >= 0) & ok)
            fol = fol[ok[leader[fol]]]
            self._set_data(art["links"], _polylines(np.stack([v[leader[fol]], v[fol]])))
            # fading trails: _TRAIL_BANDS pieces per drone, the older the fainter
            self._draw_trails(p, s, ok)
            # the reference
            ref = _view_coords(r.setpoint[s, self._roots[p]], self.view)
            self._set_data(art["ref"], ref[None, :])
            # failures, re-attachments
            self._set_data(art["failed"], v[failed])
            recent = [e for e in self._events[p] if 0 <= r.t[s] - e["time_s"] <= 2.0 * self.speed]
            self._set_data(art["event"], v[[e["drone"] for e in recent]] if recent else v[:0])
            # the closest pair
            cp = self.close_pair(k, p)
            if cp is not None:
                i, j, d = cp
                self._set_data(art["pair"], v[[i, j]])
                self._set_data(art["rings"], v[[i, j]])
                art["close_text"].set_text(f"{r.names[i]}-{r.names[j]} {d:.3f} m < "
                                           f"{SAFETY_DISTANCE_M:g} m")
            else:
                self._set_data(art["pair"], v[:0])
                self._set_data(art["rings"], v[:0])
                art["close_text"].set_text("")
            for i, txt in enumerate(art["labels"]):
                txt.set_visible(bool(ok[i]))
                if three_d:
                    txt.set_position((v[i, 0], v[i, 1]))
                    txt.set_3d_properties(v[i, 2], None)
                else:
                    txt.set_position((v[i, 0], v[i, 1]))
            lines = []
            if tk > r.t[-1] + 1e-9:
                lines.append(f"ended at {r.t[-1]:.2f} s ({r.status.value})")
            if recent:
                e = recent[-1]
                old = r.names[e["old"]] if e["old"] is not None else "the reference"
                new = r.names[e["new"]] if e["new"] is not None else "the reference"
                lines.append(f"{r.names[e['drone']]} re-attached {old} -> {new} at {e['time_s']:.2f} s")
            down = np.flatnonzero(failed)
            if down.size:
                fail_t = np.asarray(r.failed_at_s, dtype=float)
                named = [f"{r.names[i]} {self._failure_words[p][i]} at {fail_t[i]:.2f} s"
                         for i in down[np.argsort(fail_t[down])][:3]]
                lines.append("; ".join(named) + (f" (+{down.size - 3} more)" if down.size > 3 else ""))
            art["note"].set_text("\n".join(lines))
            art["note"].set_visible(bool(lines))
        self._time_text.set_text(f"t = {tk:7.2f} s    ({self.speed:g}x real time)")
        self._current = k

    def _draw_trails(self, p: int, s: int, ok: np.ndarray) -> None:
        r, art = self.results[p], self._art[p]
        idx = np.zeros(0, dtype=int)
        if self.trail_s > 0 and s > 0:
            k0 = int(np.searchsorted(r.t, r.t[s] - self.trail_s))
            n_pts = int(np.clip(_TRAIL_VERTICES_MAX // max(r.n_drones, 1), 2 * _TRAIL_BANDS,
                                _TRAIL_POINTS))
            idx = np.unique(np.linspace(k0, s, n_pts).round().astype(int))
        edges = np.linspace(0, idx.size - 1, _TRAIL_BANDS + 1).round().astype(int)
        level = np.asarray(r.level)
        tr = _view_coords(r.pos_w[idx], self.view) if idx.size >= 2 else None   # (P, N, D)
        for lv, lines in art["trails"].items():
            mask = ok & (level == lv)
            for b, line in enumerate(lines):
                lo, hi = edges[b], edges[b + 1]
                if tr is None or hi <= lo or not mask.any():
                    self._set_data(line, np.zeros((0, tr.shape[-1] if tr is not None else 3)))
                    continue
                age = (r.t[s] - r.t[idx[lo:hi + 1]].mean()) / self.trail_s      # 0: newest
                line.set_alpha(float(np.clip(0.6 * (1.0 - age), 0.06, 0.6)) * (0.6 if art["big"] else 1))
                self._set_data(line, _polylines(tr[lo:hi + 1][:, mask]))

    def _set_data(self, line, v: np.ndarray) -> None:
        if self.view is View.THREE_D:
            line.set_data_3d(v[:, 0], v[:, 1], v[:, 2])
        else:
            line.set_data(v[:, 0], v[:, 1])

    def render(self, k: int) -> np.ndarray:
        """Frame ``k`` as an RGB image, shape (height, width, 3), uint8."""
        self._update(int(k))
        self._fig.canvas.draw()
        img = np.asarray(self._fig.canvas.buffer_rgba())[..., :3].copy()
        img[self._overlay_mask] = self._overlay
        return img

    def project(self, k: int, pos_w: np.ndarray, panel: int = 0) -> np.ndarray:
        """Pixel coordinates in frame ``k`` of world points ``pos_w`` (M, 3) [m] drawn in ``panel``.

        Returns
        -------
        ndarray, shape (M, 2)
            ``(column, row)`` in pixels from the frame's top-left corner, continuous: pixel
            ``(c, r)`` covers ``[c, c + 1) x [r, r + 1)``. The frame is drawn first, as in
            :meth:`render`, so that the camera and the 3-D projection are those of frame ``k``.
        """
        self.render(k)
        ax = self._axes[panel]
        v = _view_coords(np.asarray(pos_w, dtype=float).reshape(-1, 3), self.view)
        if self.view is View.THREE_D:
            from mpl_toolkits.mplot3d import proj3d

            xs, ys, _ = proj3d.proj_transform(v[:, 0], v[:, 1], v[:, 2], ax.get_proj())
            disp = ax.transData.transform(np.column_stack([xs, ys]))
        else:
            disp = ax.transData.transform(v)
        height = self._fig.canvas.get_width_height()[1]
        return np.column_stack([disp[:, 0], height - disp[:, 1]])

    def close(self) -> None:
        """Release the figure."""
        self._fig = None
        self._current = None


# ================================================================ writing
def _gif_palette(colors: Sequence[str]):
    """A fixed 256-colour palette image: greys, and each colour blended with white in 8 steps
    (what antialiasing and the fading trails produce), so colours do not flicker between frames."""
    from matplotlib.colors import to_rgb
    from PIL import Image

    entries = [(g, g, g) for g in np.linspace(0, 255, 32).round().astype(int)]
    for c in colors:
        rgb = np.array(to_rgb(c)) * 255
        for a in np.linspace(1.0, 0.125, 8):
            entries.append(tuple(int(round(v)) for v in a * rgb + (1 - a) * 255))
    entries = list(dict.fromkeys(entries))[:256]
    entries += [(255, 255, 255)] * (256 - len(entries))
    pal = Image.new("P", (1, 1))
    pal.putpalette([v for e in entries for v in e])
    return pal


def animate(results, out_path: str | Path, *, fps: float = 30.0, speed: float | str | None = "auto",
            trail_s: float | None = None, view: View | str = View.THREE_D,
            window_s: tuple[float | None, float | None] | str | None = None,
            size_px: tuple[int, int] | str | None = None, titles: Sequence[str] | None = None,
            progress: bool = False) -> AnimationOutput:
    """Write an MP4 or GIF movie of one or two results (module docstring for what it shows).

    Parameters
    ----------
    results : SimResult, path, or a sequence of one or two of them
        The flights; two are drawn side by side with one camera.
    out_path : str or Path
        ``*.mp4`` (H.264 through the ``imageio-ffmpeg`` wheel's ffmpeg) or ``*.gif`` (Pillow,
        fixed palette, looping); written to a temporary file next to it, then renamed.
    fps, speed, trail_s, view, size_px, titles
        As in :class:`Animation`; ``speed="auto"`` by default.
    window_s : (T0, T1) or "T0:T1", optional
        Flight times of the first and last frames [s].
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    AnimationOutput
        The path written, the frame count, fps, speed, size and the time taken.

    Notes
    -----
    A GIF's frames are kept in memory until it is written (Pillow writes a GIF at once):
    about one byte per pixel and frame, less where frames differ little. GIF frame durations are
    multiples of 10 ms, so 30 fps plays at 33.3 fps (30 ms frames); 20 or 25 fps are exact.

    Examples
    --------
    >>> from hiform import simulate
    >>> res = simulate(controller="lqr-i", reference="step", duration_s=2.0)
    >>> import tempfile, pathlib
    >>> out = animate(res, pathlib.Path(tempfile.mkdtemp()) / "step.gif", fps=5, size_px=(320, 240))
    >>> out.n_frames, out.size_px
    (11, (320, 240))
    """
    t_start = time.perf_counter()
    out_path = check_out_path(out_path)
    fmt = out_path.suffix.lower()
    if isinstance(window_s, str):
        window_s = parse_window(window_s)
    anim = Animation(results, fps=fps, speed=speed, trail_s=trail_s, view=view, window_s=window_s,
                     size_px=size_px, titles=titles, even_size=(fmt == ".mp4"))
    if not out_path.parent.is_dir():
        raise AnimationError(f"--out {out_path}: no such folder {out_path.parent}")
    from tqdm import tqdm

    tmp = out_path.with_name(f".{out_path.stem}.part{fmt}")
    bar = tqdm(total=anim.n_frames, desc="hiform animate", unit="frame", disable=not progress,
               leave=False)
    try:
        if fmt == ".mp4":
            import imageio_ffmpeg

            writer = imageio_ffmpeg.write_frames(str(tmp), anim.size_px, fps=anim.fps, quality=8,
                                                 macro_block_size=2, ffmpeg_log_level="error")
            writer.send(None)
            try:
                for k in range(anim.n_frames):
                    writer.send(anim.render(k).tobytes())
                    bar.update()
            finally:
                writer.close()
        else:
            from PIL import Image

            frames, palette = [], None
            for k in range(anim.n_frames):
                img = anim.render(k)
                if palette is None:  # after the first frame: the level colours are known
                    palette = _gif_palette(list(anim._level_colors) + [HIGHLIGHT_COLOR, EVENT_COLOR])
                frames.append(Image.fromarray(img).quantize(palette=palette, dither=Image.Dither.NONE))
                bar.update()
            frames[0].save(tmp, save_all=True, append_images=frames[1:], loop=0, optimize=False,
                           duration=max(10, int(round(1000.0 / anim.fps))))
        tmp.replace(out_path)
    finally:
        bar.close()
        anim.close()
        if tmp.exists():
            tmp.unlink()
    return AnimationOutput(path=out_path, n_frames=anim.n_frames, fps=anim.fps, speed=anim.speed,
                           size_px=anim.size_px, window_s=anim.window_s,
                           wall_time_s=time.perf_counter() - t_start)


# ================================================================ command line
def _fps_arg(text: str) -> float:
    import argparse

    v = finite_float(text)
    if v is None or not 0 < v <= 120:
        raise argparse.ArgumentTypeError(f"must be a number of frames per second in (0, 120], "
                                         f"got {shown(text)}")
    return v


def add_animate_parser(sub) -> None:
    """Register ``hiform animate`` on the subparsers ``sub`` of :mod:`hiform.cli`."""
    import argparse

    p = sub.add_parser("animate", help="write an MP4 or GIF movie of one or two saved results")
    p.add_argument("results", nargs="+", metavar="RESULT",
                   help="result.npz or the folder `hiform run --out` wrote; two are drawn side by side")
    p.add_argument("--out", required=True, type=Path, help="FILE.mp4 or FILE.gif")
    p.add_argument("--fps", type=_fps_arg, default=30.0, help="frames per second (default 30)")
    p.add_argument("--speed", default="auto",
                   help="flight seconds per movie second, or auto (default: real time up to 30 s of "
                        "flight, else the smallest of 2, 5, 10, 20, ... that gives at most 30 s)")
    p.add_argument("--trail", type=float, default=None, metavar="S",
                   help="fading trail length [s of flight] (default 2 s of movie; 0: none)")
    p.add_argument("--view", choices=[v.value for v in View], default=View.THREE_D.value)
    p.add_argument("--window", default=None, metavar="T0:T1", help="flight times to show [s]")
    p.add_argument("--size", default=None, metavar="WxH",
                   help="frame size in pixels (default 800x600, 1280x600 for two results)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                   help="show a progress bar on stderr (default: yes)")


def cmd_animate(args) -> int:
    """``hiform animate``: write the movie and print one line about it."""
    if len(args.results) > 2:
        raise AnimationError(f"animate takes one or two results, got {len(args.results)}")
    check_out_path(args.out)
    out = animate(args.results, args.out, fps=args.fps, speed=parse_speed(args.speed),
                  trail_s=args.trail, view=args.view, window_s=parse_window(args.window),
                  size_px=parse_size(args.size), progress=args.progress)
    print(describe(out))
    return 0


def describe(out: AnimationOutput) -> str:
    """One line about a written movie."""
    movie_s = out.n_frames / out.fps
    return (f"wrote {out.path} ({out.n_frames} frames, {out.size_px[0]}x{out.size_px[1]}, "
            f"{out.fps:g} fps, {movie_s:.1f} s of movie for {out.window_s[0]:g}-{out.window_s[1]:g} s "
            f"of flight at {out.speed:g}x) in {out.wall_time_s:.1f} s")
