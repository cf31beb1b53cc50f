"""hiform's examples, shipped with the package: formation files (one per feature of the format),
a user-defined controller (``custom_pd.py``), study specs (``studies/*.toml``, ``hiform sweep``)
and tuning specs (``tune/*.toml``, ``hiform tune``).
``hiform examples`` lists them and ``hiform examples --copy DIR`` copies them out, to read, edit
and fly."""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

__all__ = ["example_files", "example_summary", "copy_examples"]


def example_files() -> list[Path]:
    """The example files, sorted by name (``.toml`` formation files and ``.py`` scripts), then the
    study specs of ``studies/`` and the tuning specs of ``tune/``."""
    root = Path(str(resources.files(__name__)))
    files = sorted(p for p in root.iterdir() if p.suffix in (".toml", ".py") and p.name != "__init__.py")
    return files + sorted((root / "studies").glob("*.toml")) + sorted((root / "tune").glob("*.toml"))


def copy_examples(directory: str | Path) -> list[Path]:
    """Copy every example into ``directory`` (created if needed); existing files are kept
    (an example the user edited is not overwritten). Returns the files written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    root = Path(str(resources.files(__name__)))
    for src in example_files():
        dst = out / src.relative_to(root)   # studies/ and tune/ keep their folder
        if not dst.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
            written.append(dst)
    return written


def example_summary(path: Path) -> str:
    """The first line of an example's docstring (``.py``) or its ``description`` or first
    comment (``.toml``)."""
    import ast

    text = Path(path).read_text(encoding="utf-8")
    if Path(path).suffix == ".py":
        doc = ast.get_docstring(ast.parse(text)) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("description"):
            return line.split("=", 1)[1].strip().strip('"')
        if line.startswith("#"):
            return line.lstrip("# ").strip()
    return ""
