"""hiform's examples, shipped with the package: formation files (one per feature of the format)
and a user-defined controller (``custom_pd.py``). ``hiform examples`` lists them and
``hiform examples --copy DIR`` copies them out, to read, edit and fly."""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

__all__ = ["example_files", "copy_examples"]


def example_files() -> list[Path]:
    """The example files, sorted by name (``.toml`` formation files and ``.py`` scripts)."""
    root = Path(str(resources.files(__name__)))
    return sorted(p for p in root.iterdir() if p.suffix in (".toml", ".py") and p.name != "__init__.py")


def copy_examples(directory: str | Path) -> list[Path]:
    """Copy every example into ``directory`` (created if needed); existing files are kept
    (an example the user edited is not overwritten). Returns the files written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for src in example_files():
        dst = out / src.name
        if not dst.exists():
            shutil.copyfile(src, dst)
            written.append(dst)
    return written
