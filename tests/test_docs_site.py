"""The documentation site: ``mkdocs build --strict`` passes, every page of the nav exists, and
docs/architecture.md names existing code for every equation and table of the paper."""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
ARCHITECTURE = DOCS / "architecture.md"

# What the equation table must cover (issue 25): each entry must be the first cell of a row.
REQUIRED_ROWS = ("Eqs. 1-6", "Eqs. 3-4", "Eqs. 7-8", "Eqs. 14-15", "Eqs. 18-27", "Eqs. 28-31",
                 "Eqs. 32-33", "Eq. 34", "Eqs. 35-36", "Table 1", "Table 2", "Table 3", "Table 4",
                 "Tables 5-7", "Table 8", "Table 9")


def _config() -> dict:
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))


def _nav_files(nav) -> list[str]:
    """Every page file of an mkdocs nav (nested lists of {title: file or list})."""
    out: list[str] = []
    for item in nav:
        values = item.values() if isinstance(item, dict) else [item]
        for v in values:
            if isinstance(v, list):
                out.extend(_nav_files(v))
            else:
                out.append(v)
    return out


def _resolve(name: str):
    """The object a dotted name ``hiform.module.attr...`` names: the longest importable module
    prefix, then attributes; raises if any part is missing."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is None or not ".".join(parts[:i]).startswith(exc.name):
                raise
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(name)


def _section(text: str, heading: str) -> str:
    start = text.index(f"## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else None]


def _table_rows(section: str) -> list[list[str]]:
    rows = []
    for line in section.splitlines():
        if line.startswith("|") and not re.match(r"^\|[-| ]+\|$", line):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[1:]  # the header aside


def _code_names(cell: str) -> list[str]:
    return re.findall(r"`(hiform(?:\.\w+)+)`", cell)


def test_mkdocs_build_strict(tmp_path):
    """The site builds with warnings as errors (griffe's docstring warnings included), offline,
    and the API pages hold the docstrings mkdocstrings rendered."""
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "WARNING" not in proc.stderr, proc.stderr
    api = (site / "api" / "hiform" / "index.html").read_text(encoding="utf-8")
    assert 'id="hiform.simulation.simulate"' in api
    assert 'id="hiform.result.SimResult"' in api
    # Sphinx roles of the docstrings are shown as code, not as ":func:" text (docs/hooks).
    metrics = (site / "api" / "metrics" / "index.html").read_text(encoding="utf-8")
    assert "<code>kinetic_energy</code>" in metrics
    assert ":func:" not in metrics
    # Nothing the pages load (styles, scripts, fonts, images) comes from the network.
    external = re.compile(r'<(?:link|script|img)\b[^>]*\b(?:href|src)="(?:https?:)?//', re.I)
    fetched = [str(f.relative_to(site)) for f in site.rglob("*.html") if external.search(f.read_text(encoding="utf-8"))]
    assert fetched == [], fetched


def test_build_is_offline():
    """No web fonts and no plugin or script fetched from the network."""
    cfg = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert _config()["theme"]["font"] is False
    assert "http://" not in cfg and "https://" not in cfg
    assert "mermaid" not in cfg


def test_every_nav_page_exists():
    files = _nav_files(_config()["nav"])
    assert "architecture.md" in files and "benchmarks.md" in files
    missing = [f for f in files if not (DOCS / f).is_file()]
    assert not missing, missing


def test_architecture_names_existing_code_for_every_equation():
    rows = _table_rows(_section(ARCHITECTURE.read_text(encoding="utf-8"), "Where each paper equation lives"))
    firsts = [r[0] for r in rows]
    assert [r for r in REQUIRED_ROWS if r not in firsts] == []
    for row in rows:
        names = _code_names(row[-1])
        assert names, f"row {row[0]!r} names no code"
        for name in names:
            _resolve(name)


def test_architecture_guarded_internals_exist_and_numba_pin_matches():
    text = ARCHITECTURE.read_text(encoding="utf-8")
    rows = _table_rows(_section(text, "Guarded internals (Numba)"))
    assert rows
    for row in rows:
        for name in _code_names(row[1]):
            _resolve(name)
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["dependencies"]
    (pin,) = [d for d in deps if d.startswith("numba")]
    assert f"**`{pin}`**" in text


def test_docs_extra_is_in_test_extra():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]
    assert extras["docs"]
    assert set(extras["docs"]) <= set(extras["test"])


@pytest.mark.parametrize("name", ["hiform.nothing_here", "hiform.dynamics.no_such_function"])
def test_resolve_rejects_a_missing_name(name):
    with pytest.raises((ImportError, AttributeError)):
        _resolve(name)
