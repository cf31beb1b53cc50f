"""Hierarchical leader-follower formations (moving to one module per concept)."""

from __future__ import annotations

from hiform.formation.tree import *  # noqa: F401,F403
from hiform.formation.tree import __all__  # noqa: F401
