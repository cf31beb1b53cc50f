"""Compare two report directories of ``hiform reproduce`` (or ``hiform compare``) numerically.

    python scripts/compare_reports.py OLD_DIR NEW_DIR [--rtol 0]

Walks both ``metrics.json`` documents and lists every difference: a key on one side only, a
different string or flag, or numbers farther apart than ``rtol`` (relative; default 0: equal
bit for bit). Wall times, timestamps and the output directory are left out (keys
``wall_time_s``, ``job_wall_time_s``, ``total_wall_time_s``, ``created_utc``, ``out_dir``).
It also compares ``report.md`` line by line with those figures masked, and the PNG figures
pixel by pixel. Exit status 0 when nothing differs, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

IGNORED = {"wall_time_s", "job_wall_time_s", "total_wall_time_s", "created_utc", "out_dir"}


def diff(a, b, path="", rtol=0.0, out=None):
    """Every difference between two JSON values, as lines."""
    out = [] if out is None else out
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k in IGNORED:
                continue
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'new' if k in b else 'old'}")
            else:
                diff(a[k], b[k], f"{path}/{k}", rtol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} vs {len(b)} items")
        for i, (x, y) in enumerate(zip(a, b)):
            diff(x, y, f"{path}[{i}]", rtol, out)
    elif (isinstance(a, (int, float)) and isinstance(b, (int, float))
          and not isinstance(a, bool) and not isinstance(b, bool)):
        if not (a == b or math.isclose(a, b, rel_tol=rtol, abs_tol=0.0)):
            out.append(f"{path}: {a!r} vs {b!r}")
    elif a != b:
        out.append(f"{path}: {str(a)[:80]!r} vs {str(b)[:80]!r}")
    return out


_MASKS = [re.compile(r"on \d{4}-\d\d-\d\dT[\d:+]+"), re.compile(r"total time \*\*[\d.]+ s\*\*")]


def _masked_report(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    out, section = [], ""
    for line in lines:
        if line.startswith("## "):
            section = line
        for m in _MASKS:
            line = m.sub("<masked>", line)
        if section == "## Runs" and line.startswith("| "):  # its 6th column is the wall time
            cells = line.split("|")
            cells[6] = " <wall> "
            line = "|".join(cells)
        out.append(line)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", type=Path)
    p.add_argument("new", type=Path)
    p.add_argument("--rtol", type=float, default=0.0)
    args = p.parse_args(argv)
    a = json.loads((args.old / "metrics.json").read_text())
    b = json.loads((args.new / "metrics.json").read_text())
    problems = diff(a, b, rtol=args.rtol)
    ra, rb = _masked_report(args.old / "report.md"), _masked_report(args.new / "report.md")
    if ra != rb:
        import difflib

        problems += ["report.md: " + d for d in difflib.unified_diff(ra, rb, lineterm="", n=0)][:40]
    import numpy as np
    from matplotlib.image import imread

    figs = sorted(p.name for p in (args.old / "figures").glob("*.png"))
    if figs != sorted(p.name for p in (args.new / "figures").glob("*.png")):
        problems.append("figures: different files")
    for name in figs:
        fb = args.new / "figures" / name
        if fb.exists() and not np.array_equal(imread(args.old / "figures" / name), imread(fb)):
            problems.append(f"figures/{name}: pixels differ")
    print("\n".join(problems) if problems else
          f"same: metrics.json ({'bit for bit' if args.rtol == 0 else f'rtol {args.rtol:g}'}), "
          f"report.md, {len(figs)} figures (wall times and timestamps aside)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
