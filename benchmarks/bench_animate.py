"""Render times of ``hiform animate`` (issue 16): the paper's step run and a 1,000-drone tree.

Prints, for each movie: frames, size, wall time (rendering and encoding), milliseconds per frame,
file size and the process's peak memory; and the time per frame of each view on the step run.
Nothing is asserted. Run from the repository root, one benchmark at a time (2-core machines):

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_animate.py           # about 4-6 min
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_animate.py --quick   # 10 s windows, ~1 min
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import CpuMeter, loadavg, peak_rss_mib  # noqa: E402


def _movie(label: str, result, path: Path, **options) -> dict:
    from hiform.report.animate import animate

    with CpuMeter() as meter:
        out = animate(result, path, **options)
    row = {"movie": label, "frames": out.n_frames, "size": f"{out.size_px[0]}x{out.size_px[1]}",
           "fps": out.fps, "speed": out.speed, "wall_s": out.wall_time_s,
           "ms_per_frame": 1e3 * out.wall_time_s / out.n_frames,
           "cpu_ms_per_frame": 1e3 * meter.own_cpus * meter.wall / out.n_frames,
           "file_mib": path.stat().st_size / 2**20, "peak_mib": peak_rss_mib()}
    print(f"{label}: {row['frames']} frames {row['size']} at {out.fps:g} fps, {out.speed:g}x: "
          f"{row['wall_s']:.1f} s ({row['ms_per_frame']:.0f} ms a frame; Python's CPU "
          f"{row['cpu_ms_per_frame']:.0f} ms a frame, ffmpeg's not included), "
          f"{row['file_mib']:.2f} MiB, peak memory {row['peak_mib']:.0f} MiB; {meter}", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 s windows instead of whole runs")
    parser.add_argument("--out", type=Path, default=None, help="keep the movies in this folder")
    args = parser.parse_args()
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="hiform-bench-animate-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    window = (0.0, 10.0) if args.quick else None

    from hiform import simulate
    from hiform.formation import generate_formation
    from hiform.report.animate import Animation

    rows = []
    step = simulate(controller="lqr-i", reference="step")
    rows.append(_movie("paper step, MP4 (defaults)", step, out_dir / "step.mp4", window_s=window))
    rows.append(_movie("paper step, GIF 480x360 15 fps", step, out_dir / "step.gif", fps=15,
                       size_px=(480, 360), window_s=window))
    for view in ("3d", "top", "side"):
        anim = Animation(step, fps=2, view=view)
        anim.render(0)
        with CpuMeter() as meter:
            for k in range(1, 21):
                anim.render(k)
        print(f"paper step, view {view}: {1e3 * meter.wall / 20:.0f} ms a frame (800x600, "
              f"rendering only; {meter})", flush=True)

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the generated tree's long offsets (over 100 m) are meant
        tree = generate_formation("tree", 1000, branching=3, spacing_m=1.0)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the generated tree's long offsets (over 100 m) are meant
        big = simulate(tree, "lqr-i", "step", record_every=5)
    print(f"1,000-drone tree ({tree.depth} levels), LQR-I step {big.t[-1]:g} s, every 5th sample: "
          f"simulated in {time.perf_counter() - t0:.1f} s", flush=True)
    rows.append(_movie("1,000-drone tree, MP4 (defaults)", big, out_dir / "tree1000.mp4",
                       window_s=window))
    rows.append(_movie("1,000-drone tree, MP4 top view", big, out_dir / "tree1000_top.mp4",
                       view="top", window_s=window))

    print(f"\nload average {loadavg()}")
    print("| movie | frames | size | wall time | per frame (wall / Python CPU) | file | peak memory |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['movie']} | {r['frames']} | {r['size']} | {r['wall_s']:.1f} s | "
              f"{r['ms_per_frame']:.0f} / {r['cpu_ms_per_frame']:.0f} ms | {r['file_mib']:.2f} MiB | "
              f"{r['peak_mib']:.0f} MiB |")
    print(f"(movies in {out_dir})")


if __name__ == "__main__":
    main()
