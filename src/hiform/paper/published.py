"""The paper's published values, as transcribed (typos included), for side-by-side comparison.

These numbers are only ever *compared with*: no simulation, metric or figure reads them.
The data file is ``hiform/data/paper_tables.json`` (a copy of the project's transcription).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

__all__ = ["tables", "table4", "distance_table", "UNRELIABLE_PAIRS", "PAPER_REFERENCES",
           "DISTANCE_TABLE_NUMBER", "DISTANCE_TABLE_OF", "TABLE_KEY_OF_CONTROLLER"]

PAPER_REFERENCES = ("step", "eight", "spiral")
"""The references of Tables 4-8, as the paper flew them."""

DISTANCE_TABLE_NUMBER = dict(zip(PAPER_REFERENCES, (5, 6, 7)))
"""The number of the distance table (Tables 5-7) of each paper reference."""

DISTANCE_TABLE_OF = {ref: f"table{n}_distances_{ref}" for ref, n in DISTANCE_TABLE_NUMBER.items()}
"""The key of each paper reference's distance table in the transcription."""

TABLE_KEY_OF_CONTROLLER = {"lqr-i": "lqr_int", "smc-pd": "smc_pd"}
"""How the transcription's keys name each controller (``KE_max_lqr_int_J``, ``d_min_smc_pd``)."""

# Entries the paper gets wrong (docs/paper-notes.md, "Errata": Table 5 row f4; Table 6 SMC f4-f9).
UNRELIABLE_PAIRS = {
    ("step", "lqr-i"): ("f4-f8", "f4-f9"),
    ("step", "smc-pd"): ("f4-f8", "f4-f9"),
    ("eight", "smc-pd"): ("f4-f9",),
}


@lru_cache(maxsize=1)
def tables() -> dict:
    """All transcribed tables (the JSON document)."""
    text = resources.files("hiform").joinpath("data/paper_tables.json").read_text()
    return json.loads(text)


def table4(reference: str) -> dict:
    """Table 4's row for ``reference`` in {"step", "eight", "spiral"}."""
    return dict(tables()["table4_performance"][reference])


def distance_table(reference: str, controller: str) -> dict[str, float]:
    """d_min of Tables 5-7 for a reference and a controller ("lqr-i" or "smc-pd"), keyed "A-B"."""
    key = "d_nom" if controller == "nominal" else f"d_min_{TABLE_KEY_OF_CONTROLLER[controller]}"
    return dict(tables()[DISTANCE_TABLE_OF[reference]][key])
