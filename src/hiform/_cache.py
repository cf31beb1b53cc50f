"""A small on-disk memo for results of slow-to-import libraries (python-control, scipy.signal).

Importing python-control or ``scipy.signal`` takes about a second each, several times what a fresh
``hiform run`` of the paper's step needs. Results that depend only on their inputs (LQR gains,
filter state-space matrices) are therefore remembered in ``$HIFORM_CACHE_DIR`` (default
``~/.cache/hiform``), keyed by a hash of every input. A process that has the library loaded anyway
computes afresh, so in-process timings always include the real design. A result read from disk
is kept in memory for the rest of the process (an ``.npz`` read costs about a millisecond).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_dir", "memo_arrays"]

_IN_MEMORY: dict[Path, dict] = {}


def cache_dir() -> Path:
    """``$HIFORM_CACHE_DIR``, else ``$XDG_CACHE_HOME/hiform``, else ``~/.cache/hiform``."""
    root = os.environ.get("HIFORM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "hiform")
    return Path(root)


def memo_arrays(kind: str, inputs: tuple, compute: Callable[[], dict], *, library: str) -> dict:
    """``compute()`` (a dict of arrays), remembered on disk unless ``library`` is already imported.

    Parameters
    ----------
    kind : str
        Name of the computation (part of the file name).
    inputs : tuple of array_like
        Everything the result depends on.
    compute : callable
        Returns a dict of NumPy arrays.
    library : str
        The slow module ``compute`` imports; when it is in ``sys.modules`` the memo is bypassed.
    """
    if library in sys.modules:
        return compute()
    h = hashlib.sha256(kind.encode())
    for a in inputs:
        arr = np.ascontiguousarray(a, dtype=float)
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    path = cache_dir() / f"{kind}-{h.hexdigest()[:32]}.npz"
    if path in _IN_MEMORY:
        return {k: v.copy() for k, v in _IN_MEMORY[path].items()}
    try:
        with np.load(path) as data:
            out = {k: data[k] for k in data.files}
        _IN_MEMORY[path] = {k: v.copy() for k, v in out.items()}
        return out
    except (OSError, KeyError, ValueError):
        pass
    out = compute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
        np.savez(tmp, **out)
        tmp.replace(path)
    except OSError:
        pass  # a read-only home is fine: the result is computed again next time
    return out
