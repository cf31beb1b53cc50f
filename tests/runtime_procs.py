"""Helpers of the runtime's tests: a ``hiform`` command in the background whose stderr is read as it
comes (waits on its lines, never fixed sleeps), the process table, a four-drone formation."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")
HEAD = [sys.executable, "-c", "import sys; from hiform.cli import main; sys.exit(main())"]

SMALL = """\
description = "four drones: L, a (under L), b (under a), c (under L)"

[[drone]]
name = "L"
initial_position_m = [0.0, 0.0, 0.0]

[[drone]]
name = "a"
leader = "L"
offset_m = [1.0, 0.0, 0.0]
initial_position_m = [1.0, 0.0, 0.0]

[[drone]]
name = "b"
leader = "a"
offset_m = [1.0, 0.0, 0.0]
initial_position_m = [2.0, 0.0, 0.0]

[[drone]]
name = "c"
leader = "L"
offset_m = [-1.0, 0.0, 0.0]
initial_position_m = [-1.0, 0.0, 0.0]
"""

TABLE = re.compile(r"^hiform fly:\s+(\S+)\s+pid (\d+)\s+host (\S+)$")
STATUS = re.compile(r"^hiform fly: t = ([\d.]+) s: (\d+)/(\d+) drones alive")


def child_env():
    return dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def gone(pid: int) -> bool:
    """True when ``pid`` is not in the process table (or only a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_until(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    """Poll ``pred`` until it holds or ``timeout_s`` passed; its last value."""
    end = time.monotonic() + timeout_s
    while True:
        if pred():
            return True
        if time.monotonic() > end:
            return False
        time.sleep(step_s)


class Proc:
    """A ``hiform`` command run in the background, its stderr read line by line as it comes."""

    def __init__(self, *args):
        self.p = subprocess.Popen([*HEAD, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=child_env())
        self.lines: list[str] = []
        self.out = ""
        self.cond = threading.Condition()
        self._threads = [threading.Thread(target=self._read_err, daemon=True),
                         threading.Thread(target=self._read_out, daemon=True)]
        for th in self._threads:
            th.start()

    def _read_err(self):
        for line in self.p.stderr:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def _read_out(self):
        self.out = self.p.stdout.read()

    def wait_line(self, pred, timeout_s: float):
        """The first stderr line for which ``pred`` is true (a match object or True), waiting at most
        ``timeout_s``; fails the test with what came otherwise."""
        end = time.monotonic() + timeout_s
        seen = 0
        with self.cond:
            while True:
                for line in self.lines[seen:]:
                    m = pred(line)
                    if m:
                        return m
                seen = len(self.lines)
                left = end - time.monotonic()
                if left <= 0 or (self.p.poll() is not None and not self._threads[0].is_alive()):
                    pytest.fail(f"no such line within {timeout_s:g} s; stderr:\n" + "\n".join(self.lines[-30:]))
                self.cond.wait(min(left, 0.5))

    def flying_at(self, t_s: float, timeout_s: float = 150.0):
        """Wait for a status line at flight time >= ``t_s``."""
        return self.wait_line(lambda s: (m := STATUS.match(s)) and float(m.group(1)) >= t_s and m, timeout_s)

    def pids(self) -> dict[str, int]:
        """drone -> pid, from the table printed at start."""
        with self.cond:
            return {m.group(1): int(m.group(2)) for s in self.lines if (m := TABLE.match(s))}

    def wait(self, timeout_s: float) -> int:
        code = self.p.wait(timeout=timeout_s)
        for th in self._threads:
            th.join(timeout=5)
        return code

    def stop(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)
