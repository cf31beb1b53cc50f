"""Open a report.html in headless Chromium and save a screenshot (issue 16's offline check).

    python scripts/screenshot_report.py hiform-report/report.html [--out shot.png]
        [--width 1280] [--height 4000] [--browser chromium]

Chromium comes from the distribution (``apt-get install -y chromium``). It runs with networking,
updates and sync off, so a page that needed the network would show it (broken images); the
report embeds everything. Exit status: Chromium's, or 2 when no browser is found.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("html", type=Path)
    p.add_argument("--out", type=Path, default=None, help="PNG (default: next to the page)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=4000)
    p.add_argument("--browser", default=None, help="executable (default: chromium, chromium-browser)")
    args = p.parse_args(argv)
    browser = args.browser or next((b for b in ("chromium", "chromium-browser", "google-chrome")
                                    if shutil.which(b)), None)
    if browser is None:
        print("screenshot_report: no Chromium found (apt-get install -y chromium)", file=sys.stderr)
        return 2
    page = args.html.resolve()
    out = (args.out or page.with_suffix(".png")).resolve()
    with tempfile.TemporaryDirectory() as profile:
        cmd = [browser, *FLAGS, f"--user-data-dir={profile}", f"--window-size={args.width},{args.height}",
               f"--screenshot={out}", page.as_uri()]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 or not out.exists():
        print(proc.stderr[-2000:], file=sys.stderr)
        return proc.returncode or 1
    print(f"screenshot of {page} written to {out} ({out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
