"""A results folder kept as safely as a database: one writer at a time (a lock), and a manifest
of the finished chunks that tells a whole chunk from a damaged one.

**The lock.** ``hiform sweep run`` (fresh or ``--resume``), ``hiform sweep rerun`` and ``hiform
tune`` hold :data:`LOCK_FILE` in their output folder while they write: a file naming the holder
(host, pid, command, start time), locked with :func:`fcntl.flock`, which the kernel releases when
its holder dies however it dies. A second writer is refused in one line naming the holder. A lock
file left by a holder that died (``SIGKILL``, a crash) is taken over with a note; one that names
another host is taken over only when its lock is free there too (a shared file system that does
not pass locks between hosts cannot tell a dead holder from a live one, so hiform refuses and
says which file to delete once that process has gone). Where :mod:`fcntl` is missing (Windows),
the file is created exclusively and a holder on this host whose pid has gone counts as dead.

**The manifest** (:data:`MANIFEST_FILE`, a JSON line per chunk) is appended after each chunk's
atomic rename: the chunk's file name, its rows, its run indices (as ``[first, last]`` ranges)
and the SHA-256 of its bytes. :func:`check_chunks` compares the folder with it: a chunk whose
bytes differ, that does not read as Parquet with the study's columns, whose rows are not the
listed runs, that repeats runs of another chunk, or that is not listed at all is reported. Readers
(``sweep show``, ``plot``, ``rerun``) say so in one line and leave it out; ``--resume`` sets it
aside (renamed ``_damaged-<name>``, kept, skipped by Parquet readers) and flies its runs again.
A chunk that is whole but unlisted (a kill between the rename and the manifest line) is listed
by ``--resume`` instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from hiform.errors import ConfigError

__all__ = ["LOCK_FILE", "MANIFEST_FILE", "FolderLock", "folder_lock", "current_writer", "Listing", "check_chunks",
           "append_manifest", "rewrite_manifest", "set_aside", "ranges_of", "indices_of"]

LOCK_FILE = "_lock.json"
MANIFEST_FILE = "_manifest.jsonl"
DAMAGED_PREFIX = "_damaged-"

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


# ------------------------------------------------------------------ the lock
def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # someone else's process
        return True
    except OSError:  # pragma: no cover - e.g. Windows without the process
        return False
    return True


def _holder_text(h: dict) -> str:
    extra = ", ".join(str(h[k]) if k == "command" else f"since {h[k]}"
                      for k in ("command", "started") if h.get(k))
    return f"pid {h.get('pid', '?')} on host {h.get('host', '?')}" + (f" ({extra})" if extra else "")


@dataclass
class FolderLock:
    """A held lock of a results folder (:func:`folder_lock`); :attr:`note` says whether a dead
    writer's lock was taken over."""

    path: Path
    fd: int
    note: str = ""

    def release(self) -> None:
        """Remove the lock file and let it go (removed first, so that a process waiting on the
        old file sees it gone and tries again)."""
        if self.fd < 0:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        os.close(self.fd)
        self.fd = -1


def _read_holder(fd: int) -> dict:
    os.lseek(fd, 0, os.SEEK_SET)
    data = b""
    while chunk := os.read(fd, 65536):
        data += chunk
    try:
        h = json.loads(data.decode("utf-8")) if data.strip() else {}
    except (UnicodeDecodeError, json.JSONDecodeError):
        h = {"host": "?", "pid": "?", "damaged": True}
    return h if isinstance(h, dict) else {"host": "?", "pid": "?"}


def _acquire(path: Path, me: dict) -> FolderLock:
    host = me["host"]
    for _ in range(50):   # the file can be removed under us by a releasing holder: try again
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _read_holder(fd)
            os.close(fd)
            raise ConfigError(f"{path.parent}: in use by another writer ({_holder_text(holder)}): "
                              f"one writer per results folder; wait for it to end, or use another --out") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        old = _read_holder(fd)
        note = ""
        if old:
            if old.get("host") not in (host, None) and old.get("host") != "?":
                # locked nowhere we can see, but written on another host: it may be running there
                os.close(fd)
                raise ConfigError(f"{path.parent}: in use by {_holder_text(old)}, which this host "
                                  f"cannot check: if no hiform runs there any more, delete {path}")
            note = (f"{path.parent}: taking over the lock of a writer that ended without "
                    f"releasing it ({_holder_text(old)})")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(me) + "\n").encode("utf-8"))
        os.fsync(fd)
        return FolderLock(path=path, fd=fd, note=note)
    raise ConfigError(f"{path}: could not take the lock (it kept changing)")  # pragma: no cover


def _acquire_exclusive(path: Path, me: dict) -> FolderLock:  # pragma: no cover - without fcntl
    for _ in range(2):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            fd = os.open(path, os.O_RDONLY)
            holder = _read_holder(fd)
            os.close(fd)
            pid = holder.get("pid")
            if holder.get("host") == me["host"] and isinstance(pid, int) and not _alive(pid):
                os.unlink(path)
                note = (f"{path.parent}: taking over the lock of a writer that ended without "
                        f"releasing it ({_holder_text(holder)})")
                lock = _acquire_exclusive(path, me)
                lock.note = note
                return lock
            raise ConfigError(f"{path.parent}: in use by another writer ({_holder_text(holder)}): "
                              f"one writer per results folder; wait for it to end, or use another --out")
        os.write(fd, (json.dumps(me) + "\n").encode("utf-8"))
        os.fsync(fd)
        return FolderLock(path=path, fd=fd)
    raise ConfigError(f"{path}: could not take the lock")


@contextlib.contextmanager
def folder_lock(out_dir: str | Path, command: str) -> Iterator[FolderLock]:
    """Hold the lock of ``out_dir`` (created if need be) for the block; a second writer gets a
    one-line :class:`ConfigError`. A note about a dead writer's lock taken over goes to stderr."""
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(f"{out_dir}: not a folder") from None
    me = {"host": socket.gethostname(), "pid": os.getpid(), "command": command,
          "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    path = out_dir / LOCK_FILE
    lock = _acquire(path, me) if fcntl is not None else _acquire_exclusive(path, me)
    if lock.note:
        print(f"hiform: note: {lock.note}", file=sys.stderr, flush=True)
    ok = False
    try:
        yield lock
        ok = True
    finally:
        lock.release()
        if created and not ok:   # refused before it wrote anything: leave no empty folder
            with contextlib.suppress(OSError):
                out_dir.rmdir()


def current_writer(out_dir: str | Path) -> dict | None:
    """The holder of ``out_dir``'s lock (host, pid, command, start) while a writer is at work
    there, else None (a lock file a dead writer left is no writer)."""
    path = Path(out_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        if fcntl is None:  # pragma: no cover
            h = _read_holder(fd)
            return h if h.get("host") == socket.gethostname() and _alive(h.get("pid", -1)) else None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_holder(fd) or {"host": "?", "pid": "?"}
        return None
    finally:
        os.close(fd)


def writer_text(h: dict) -> str:
    """A lock holder in words."""
    return _holder_text(h)


# ------------------------------------------------------------------ the manifest
def ranges_of(indices) -> list[list[int]]:
    """Sorted run indices as ``[first, last]`` ranges.

    >>> ranges_of([0, 1, 2, 5, 7, 8])
    [[0, 2], [5, 5], [7, 8]]
    """
    idx = np.sort(np.asarray(indices, dtype=np.int64))
    if not idx.size:
        return []
    breaks = np.flatnonzero(np.diff(idx) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [idx.size - 1]])
    return [[int(idx[a]), int(idx[b])] for a, b in zip(starts, ends)]


def indices_of(ranges) -> np.ndarray:
    """The inverse of :func:`ranges_of`."""
    parts = [np.arange(a, b + 1, dtype=np.int64) for a, b in ranges]
    return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)


def _entry(name: str, data: bytes, indices) -> dict:
    return {"file": name, "rows": int(len(indices)), "runs": ranges_of(indices),
            "sha256": hashlib.sha256(data).hexdigest()}


def append_manifest(out_dir: Path, name: str, data: bytes, indices) -> None:
    """List chunk ``name`` (whose file holds ``data``, the rows of runs ``indices``) in the
    manifest: one line, written in one call and flushed to disk."""
    line = (json.dumps(_entry(name, data, indices)) + "\n").encode("utf-8")
    fd = os.open(out_dir / MANIFEST_FILE, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def rewrite_manifest(out_dir: Path, entries: list[dict]) -> None:
    """Replace the manifest by ``entries`` (atomically)."""
    from hiform.files import write_text_atomic

    write_text_atomic(out_dir / MANIFEST_FILE, "".join(json.dumps(e) + "\n" for e in entries))


def _read_manifest(out_dir: Path) -> dict[str, dict]:
    path = out_dir / MANIFEST_FILE
    if not path.exists():
        return {}
    out = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue   # a line cut by a kill: its chunk counts as unlisted
        if isinstance(e, dict) and isinstance(e.get("file"), str):
            out[e["file"]] = e
    return out


@dataclass
class Listing:
    """What :func:`check_chunks` found in a folder.

    Attributes
    ----------
    good : list of dict
        Manifest entries of the whole chunks, in file-name order.
    problems : dict
        File name -> why it cannot be trusted (damaged, unlisted, repeated runs).
    adoptable : dict
        File name -> manifest entry, for whole chunks that are merely unlisted.
    """

    good: list = field(default_factory=list)
    problems: dict = field(default_factory=dict)
    adoptable: dict = field(default_factory=dict)

    @property
    def readable(self) -> list:
        """Entries of the chunks a reader reads: the whole ones, listed or not."""
        return sorted(self.good + list(self.adoptable.values()), key=lambda e: e["file"])

    @property
    def indices(self) -> np.ndarray:
        """Run indices of :attr:`good`."""
        parts = [indices_of(e["runs"]) for e in self.good]
        return np.concatenate(parts) if parts else np.empty(0, dtype=np.int64)

    @property
    def damaged(self) -> dict:
        return {k: v for k, v in self.problems.items() if k not in self.adoptable}

    def summary(self, out_dir) -> str:
        """One line about the problems ('' without)."""
        parts = []
        if self.damaged:
            name, why = next(iter(self.damaged.items()))
            n = len(self.damaged)
            parts.append(f"{n} damaged chunk{'s' if n != 1 else ''} left out ({name}: {why}"
                         + (f"; and {n - 1} more" if n > 1 else "") + ")")
        if self.adoptable:
            name = next(iter(self.adoptable))
            n = len(self.adoptable)
            parts.append(f"{n} chunk{'s' if n != 1 else ''} not in the manifest, read anyway "
                         f"({name}; a writer is adding it, or was killed before listing it)")
        if not parts:
            return ""
        return (f"{out_dir}: " + ", ".join(parts)
                + "; hiform sweep run --resume repairs the folder (a damaged chunk is set aside "
                  "and its runs flown again)")


def _read_chunk(data: bytes, names: list[str] | None = None):
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pq.read_table(pa.BufferReader(data))


def check_chunks(out_dir: str | Path, columns: list[str] | None = None, n_runs: int | None = None) -> Listing:
    """Compare the chunk files ``runs-*.parquet`` of ``out_dir`` with its manifest (module
    docstring); ``columns``: the study's column names, ``n_runs``: its run count."""
    out_dir = Path(out_dir)
    listed = _read_manifest(out_dir)
    out = Listing()
    seen: dict[int, str] = {}
    for path in sorted(out_dir.glob("runs-*.parquet")):
        name = path.name
        try:
            data = path.read_bytes()
        except OSError as exc:
            out.problems[name] = f"cannot be read ({exc.strerror or exc})"
            continue
        entry = listed.get(name)
        if entry is not None and hashlib.sha256(data).hexdigest() != entry.get("sha256"):
            out.problems[name] = "damaged (its bytes are not those the manifest lists)"
            continue
        try:
            table = _read_chunk(data, None)
            idx = table.column("index").to_numpy()
        except Exception as exc:  # noqa: BLE001 - ArrowInvalid, OSError, ...: a damaged file
            out.problems[name] = "damaged (" + " ".join(f"{type(exc).__name__}: {exc}".split())[:160] + ")"
            continue
        if columns is not None and table.schema.names != columns:
            out.problems[name] = ("its columns are not the study's (written by another version of "
                                  "hiform?)")
            continue
        if (len(np.unique(idx)) != len(idx) or (n_runs is not None and len(idx)
                                                and (idx.min() < 0 or idx.max() >= n_runs))):
            out.problems[name] = "damaged (its run indices repeat or are out of range)"
            continue
        if entry is not None and (entry.get("rows") != len(idx)
                                  or ranges_of(idx) != entry.get("runs")):
            out.problems[name] = "damaged (its rows are not the runs the manifest lists)"
            continue
        again = sorted({seen[i] for i in idx.tolist() if i in seen})
        if again:
            out.problems[name] = f"repeats runs of {again[0]}"
            continue
        for i in idx.tolist():
            seen[i] = name
        e = _entry(name, data, idx)
        if entry is None:
            out.problems[name] = "not listed in the manifest (a writer killed before listing it)"
            out.adoptable[name] = e
            continue
        out.good.append(e)
    return out


def set_aside(out_dir: Path, name: str) -> Path:
    """Rename chunk ``name`` to ``_damaged-<name>`` (``.1``, ``.2``, ... if taken): kept, and
    skipped by Parquet readers."""
    target = out_dir / f"{DAMAGED_PREFIX}{name}"
    k = 0
    while target.exists():
        k += 1
        target = out_dir / f"{DAMAGED_PREFIX}{name}.{k}"
    os.replace(out_dir / name, target)
    return target
