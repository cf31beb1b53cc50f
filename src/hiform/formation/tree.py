"""Hierarchical leader-follower formations: a validated tree of drones.

A :class:`Formation` is a tree. Its single *root* follows the reference; every other drone has one
*leader* and an *offset* from it, and its setpoint is its leader's position plus that offset. Levels are
derived from the tree: the root is level 1, its followers level 2, and so on.

Formations come from the paper (:func:`paper_formation`, Table 2 and NOTES.md), from TOML files
(:func:`load_formation`, :func:`save_formation`) or from generators of common shapes
(:func:`generate_formation` and :data:`FORMATION_SHAPES`).

File format (TOML)::

    description = "optional text"

    [[drone]]
    name = "L"
    initial_position_m = [0.0, 0.0, 0.0]

    [[drone]]
    name = "f1"
    leader = "L"
    offset_m = [1.0, 0.0, 0.0]
    initial_position_m = [1.0, 0.0, 0.0]
    [drone.gains]          # optional per-drone controller gain overrides
    x_P = -0.11

    [levels.3]             # optional gain overrides for every drone of level 3
    x_lead = true

Exactly the drones without ``leader`` are roots, and there must be exactly one. A drone's gains are the
table of its level updated by its own ``[drone.gains]`` table; keys in neither keep the controller's
defaults. The gains are SMC-PD's (:mod:`hiform.control.smc_pd`): its defaults are Table 9's row of the
drone's level, and drones deeper than level 4 use level 4's row (:meth:`SmcPd.gains_for_level
<hiform.control.smc_pd.SmcPd.gains_for_level>`) unless the file overrides them. LQR-I's gains are
shared by all drones, as in the paper, and ignore these tables. README.md's "Formation files" section
documents every key with its unit.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hiform.errors import FormationError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "Formation",
    "GAIN_KEYS",
    "FORMATION_SHAPES",
    "paper_formation",
    "load_formation",
    "save_formation",
    "neighbour_pairs",
    "tree_formation",
    "chain_formation",
    "vee_formation",
    "line_formation",
    "grid_formation",
    "generate_formation",
    "format_formation",
    "plot_formation",
]

#: Keys allowed in a gains table (``[drone.gains]`` or ``[levels.N]``) and their value type, all for
#: the SMC-PD controller: ``x_P ... z_D`` are the outer-loop PD gains of Table 9 (x, y: [rad/m],
#: [rad s/m]; z: [1/s], [1] for the default "rate" thrust surface), ``x_lead``/``y_lead`` switch the
#: lead compensator (s + 0.01)/(s + 1) on or off, and ``K_T, K_Mx, K_My, K_Mz`` are the sliding-mode
#: switching gains as multiples (> 0, dimensionless) of Appendix A's lower bounds.
GAIN_KEYS: dict[str, type] = {
    **{f"{axis}_{kind}": float for axis in "xyz" for kind in "PD"},
    "x_lead": bool,
    "y_lead": bool,
    **{key: float for key in ("K_T", "K_Mx", "K_My", "K_Mz")},
}

_K_KEYS = ("K_T", "K_Mx", "K_My", "K_Mz")
_TOP_KEYS = ("description", "drone", "levels")
_DRONE_KEYS = ("name", "leader", "offset_m", "initial_position_m", "gains")


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _cycle_message(names: Sequence[str], leader: np.ndarray, start: int) -> str:
    """Message naming the cycle of leaders reached from drone ``start`` (which must not reach a root)."""
    path: list[int] = []
    seen: set[int] = set()
    while start not in seen:
        path.append(start)
        seen.add(start)
        start = int(leader[start])
    cycle = path[path.index(start):]
    chain = " -> ".join(repr(names[i]) for i in [*cycle, cycle[0]])
    return f"drone {names[cycle[0]]!r}: leader: cycle of leaders {chain} (every drone must lead back to the root)"


def _check_gains(gains: Any, where: str) -> dict[str, float | bool]:
    """Return a validated copy of one gains table; ``where`` prefixes error messages."""
    if not isinstance(gains, Mapping):
        raise FormationError(f"{where}: expected a table of gains, got {type(gains).__name__} {gains!r}")
    checked: dict[str, float | bool] = {}
    for key, value in gains.items():
        kind = GAIN_KEYS.get(key)
        if kind is None:
            raise FormationError(
                f"{where}: unknown gain {key!r} (valid: {', '.join(GAIN_KEYS)})"
            )
        if kind is bool:
            if not isinstance(value, (bool, np.bool_)):
                raise FormationError(f"{where}: {key}: expected true or false, got {value!r}")
            checked[key] = bool(value)
        else:
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
                raise FormationError(f"{where}: {key}: expected a number, got {value!r}")
            if not math.isfinite(float(value)):
                raise FormationError(f"{where}: {key}: expected a finite number, got {value!r}")
            if key in _K_KEYS and not float(value) > 0.0:
                raise FormationError(
                    f"{where}: {key}: expected a number > 0 (a multiple of Appendix A's lower bound), "
                    f"got {value!r}")
            checked[key] = float(value)
    return checked


@dataclass(frozen=True, eq=False, slots=True)
class Formation:
    """A hierarchical leader-follower formation: a validated tree of drones.

    Drone ``i`` follows drone ``leader[i]`` at ``offset_m[i]``: its setpoint is its leader's position
    plus the offset. Arrays are converted on construction and made read-only.

    Attributes
    ----------
    names : tuple of str
        Unique non-empty drone names, in formation order (the file order).
    leader : ndarray of int64, shape (N,)
        Index of each drone's leader; -1 for the single root.
    offset_m : ndarray of float, shape (N, 3)
        Offset from the leader in the world frame [m]; zeros for the root.
    initial_position_m : ndarray of float, shape (N, 3)
        Initial world positions [m]; no two drones may start at the same place.
    gains : tuple of (dict or None), length N
        Per-drone controller-gain overrides (keys in :data:`GAIN_KEYS`); None means the defaults.
    description : str
        Free text (the file's ``description``).

    Raises
    ------
    FormationError
        On wrong shapes, non-finite numbers, empty or duplicate names, not exactly one root, invalid
        leader indices, a drone leading itself, cycles, a root with a non-zero offset, two drones with
        the same initial position, or invalid gains.

    Examples
    --------
    >>> f = Formation(names=("L", "a"), leader=[-1, 0], offset_m=[[0, 0, 0], [-1, 0, 0]],
    ...               initial_position_m=[[0, 0, 0], [-1, 0, 0]])
    >>> f.n_drones, f.root, f.level.tolist()
    (2, 0, [1, 2])
    """

    names: tuple[str, ...]
    leader: np.ndarray
    offset_m: np.ndarray
    initial_position_m: np.ndarray
    gains: tuple[dict | None, ...] = ()
    description: str = ""
    _level: np.ndarray = field(init=False, repr=False)
    _order: np.ndarray = field(init=False, repr=False)
    _children: tuple[tuple[int, ...], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        n = len(names)
        if n == 0:
            raise FormationError("formation has no drones")
        for i, name in enumerate(names):
            if not isinstance(name, str) or not name.strip():
                raise FormationError(f"drone #{i + 1}: name: expected a non-empty string, got {name!r}")
        seen: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in seen:
                raise FormationError(
                    f"drone {name!r}: name: duplicate (drones #{seen[name] + 1} and #{i + 1})"
                )
            seen[name] = i
        object.__setattr__(self, "names", names)

        leader_in = np.asarray(self.leader)
        if leader_in.shape != (n,):
            raise FormationError(f"leader: expected shape ({n},), got {leader_in.shape}")
        if leader_in.dtype.kind not in "iu":
            if leader_in.dtype.kind == "f" and np.all(np.isfinite(leader_in)) and np.all(
                leader_in == np.round(leader_in)
            ):
                pass
            else:
                raise FormationError(f"leader: expected integer indices, got dtype {leader_in.dtype}")
        leader = _readonly(np.array(leader_in, dtype=np.int64))
        object.__setattr__(self, "leader", leader)

        for attr in ("offset_m", "initial_position_m"):
            try:
                value = np.array(getattr(self, attr), dtype=float)
            except (TypeError, ValueError) as exc:
                raise FormationError(f"{attr}: expected numbers, {exc}") from None
            if value.shape != (n, 3):
                raise FormationError(f"{attr}: expected shape ({n}, 3), got {value.shape}")
            bad = np.flatnonzero(~np.all(np.isfinite(value), axis=1))
            if bad.size:
                i = int(bad[0])
                raise FormationError(
                    f"drone {names[i]!r}: {attr}: expected finite numbers, got {value[i].tolist()}"
                )
            object.__setattr__(self, attr, _readonly(value))

        gains_in = self.gains
        if gains_in is None or (isinstance(gains_in, Sequence) and len(gains_in) == 0):
            gains_in = (None,) * n
        gains_in = tuple(gains_in)
        if len(gains_in) != n:
            raise FormationError(f"gains: expected {n} entries (one per drone), got {len(gains_in)}")
        gains = tuple(
            None if g is None else _check_gains(g, f"drone {names[i]!r}: gains")
            for i, g in enumerate(gains_in)
        )
        object.__setattr__(self, "gains", gains)
        if not isinstance(self.description, str):
            raise FormationError(f"description: expected a string, got {self.description!r}")

        for i in range(n):
            j = int(leader[i])
            if j == i:
                raise FormationError(f"drone {names[i]!r}: leader: a drone cannot lead itself")
            if not -1 <= j < n:
                raise FormationError(
                    f"drone {names[i]!r}: leader: index {j} is not a drone (valid 0..{n - 1}, -1 for the root)"
                )
        roots = np.flatnonzero(leader == -1)
        if roots.size == 0:
            raise FormationError(
                "expected exactly one root (a drone without a leader), got 0: " + _cycle_message(names, leader, 0)
            )
        if roots.size > 1:
            listed = ", ".join(repr(names[i]) for i in roots)
            raise FormationError(f"expected exactly one root (a drone without a leader), got {roots.size}: {listed}")
        root = int(roots[0])
        if np.any(self.offset_m[root] != 0.0):
            raise FormationError(
                f"drone {names[root]!r}: offset_m: the root has no leader, its offset must be zero, "
                f"got {self.offset_m[root].tolist()}"
            )

        children: list[list[int]] = [[] for _ in range(n)]
        for i in range(n):
            if i != root:
                children[int(leader[i])].append(i)
        level = np.zeros(n, dtype=np.int64)
        level[root] = 1
        order = [root]
        for i in order:  # breadth first; the list grows while iterating
            for c in children[i]:
                level[c] = level[i] + 1
                order.append(c)
        if len(order) != n:
            start = next(i for i in range(n) if level[i] == 0)
            raise FormationError(_cycle_message(names, leader, start))

        first: dict[tuple[float, ...], int] = {}
        for i, row in enumerate(self.initial_position_m):
            key = tuple(float(v) + 0.0 for v in row)
            if key in first:
                raise FormationError(
                    f"drone {names[i]!r}: initial_position_m: {list(key)} is the same as drone "
                    f"{names[first[key]]!r}'s (two drones cannot start at the same place)"
                )
            first[key] = i

        object.__setattr__(self, "_level", _readonly(level))
        object.__setattr__(self, "_order", _readonly(np.array(order, dtype=np.int64)))
        object.__setattr__(self, "_children", tuple(tuple(c) for c in children))

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickle through the constructor, so that an unpickled copy is validated and read-only too.
        return (Formation, (self.names, self.leader, self.offset_m, self.initial_position_m, self.gains,
                            self.description))

    # ------------------------------------------------------------------ derived
    @property
    def n_drones(self) -> int:
        """Number of drones N."""
        return len(self.names)

    @property
    def root(self) -> int:
        """Index of the root (the drone without a leader)."""
        return int(self._order[0])

    @property
    def level(self) -> np.ndarray:
        """Level of each drone, int (N,): the root is 1, its followers 2, ... (read-only)."""
        return self._level

    @property
    def depth(self) -> int:
        """Number of levels (the largest level)."""
        return int(self._level.max())

    @property
    def order(self) -> np.ndarray:
        """Topological (breadth-first) order, int (N,): every leader comes before its followers."""
        return self._order

    def children(self, i: int) -> tuple[int, ...]:
        """Indices of the drones led directly by drone ``i``, in formation order.

        Parameters
        ----------
        i : int
            Index of a drone.

        Returns
        -------
        tuple of int
            Its followers.

        Examples
        --------
        >>> paper_formation().children(0)
        (1, 2)
        """
        return self._children[i]

    def index(self, name: str) -> int:
        """Index of the drone called ``name``.

        Parameters
        ----------
        name : str
            A drone name.

        Returns
        -------
        int
            Its index in formation order.

        Raises
        ------
        KeyError
            If no drone has that name.

        Examples
        --------
        >>> paper_formation().index("f3")
        3
        """
        try:
            return self.names.index(name)
        except ValueError:
            shown = ", ".join(self.names[:20]) + (", ..." if self.n_drones > 20 else "")
            raise KeyError(f"no drone named {name!r} in this formation (drones: {shown})") from None

    def nominal_position_m(self, root_position: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """Nominal (setpoint) positions: root at ``root_position``, every follower at leader + offset.

        Parameters
        ----------
        root_position : sequence of 3 float, optional
            Position of the root [m].

        Returns
        -------
        ndarray, shape (N, 3)
            Nominal positions [m].

        Examples
        --------
        >>> paper_formation().nominal_position_m()[8].tolist()   # f8 = f4 + 2 = f1 + 2 + 2
        [5.0, 0.0, 0.0]
        """
        r = np.asarray(root_position, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise FormationError(f"root_position: expected 3 finite numbers, got {root_position!r}")
        pos = np.empty((self.n_drones, 3))
        pos[self.root] = r
        for i in self._order[1:]:
            pos[i] = pos[self.leader[i]] + self.offset_m[i]
        return pos

    def translated(self, shift_m: Sequence[float]) -> Formation:
        """The same formation with all initial positions shifted by ``shift_m``.

        Parameters
        ----------
        shift_m : sequence of 3 float
            Shift [m].

        Returns
        -------
        Formation
            A new formation; names, tree, offsets and gains unchanged.

        Examples
        --------
        >>> paper_formation().translated([0, 0, 1]).initial_position_m[0].tolist()
        [0.0, 0.0, 1.0]
        """
        s = np.asarray(shift_m, dtype=float)
        if s.shape != (3,) or not np.all(np.isfinite(s)):
            raise FormationError(f"shift_m: expected 3 finite numbers, got {shift_m!r}")
        return Formation(
            names=self.names,
            leader=self.leader,
            offset_m=self.offset_m,
            initial_position_m=self.initial_position_m + s,
            gains=self.gains,
            description=self.description,
        )

    # ------------------------------------------------------------------ dict / TOML form
    def to_dict(self) -> dict[str, Any]:
        """The formation as a plain dict in the TOML file layout (``drone`` list, ``description``).

        Level gains are written merged into each drone's ``gains`` table.

        Returns
        -------
        dict
            ``{"description": str (if any), "drone": [{"name", "initial_position_m", "leader",
            "offset_m", "gains"}, ...]}`` with plain Python floats.

        Examples
        --------
        >>> paper_formation().to_dict()["drone"][1]["leader"]
        'L'
        """
        drones = []
        for i, name in enumerate(self.names):
            entry: dict[str, Any] = {"name": name}
            if self.leader[i] >= 0:
                entry["leader"] = self.names[self.leader[i]]
                entry["offset_m"] = [float(v) for v in self.offset_m[i]]
            entry["initial_position_m"] = [float(v) for v in self.initial_position_m[i]]
            if self.gains[i] is not None:
                entry["gains"] = dict(self.gains[i])
            drones.append(entry)
        out: dict[str, Any] = {}
        if self.description:
            out["description"] = self.description
        out["drone"] = drones
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<dict>") -> Formation:
        """Build a formation from the TOML file layout (see the module docstring).

        Parameters
        ----------
        d : mapping
            Parsed file: ``drone`` (list of tables), optional ``description`` and ``levels``.
        source : str, optional
            Name of the origin (a file path) that starts every error message.

        Returns
        -------
        Formation
            The validated formation.

        Raises
        ------
        FormationError
            With a one-line message naming ``source``, the drone and the field at fault.

        Examples
        --------
        >>> f = Formation.from_dict({"drone": [
        ...     {"name": "L", "initial_position_m": [0, 0, 0]},
        ...     {"name": "a", "leader": "L", "offset_m": [-1, 0, 0], "initial_position_m": [-1, 0, 0]}]})
        >>> f.names
        ('L', 'a')
        """
        try:
            return _from_dict(cls, d)
        except FormationError as exc:
            raise FormationError(f"{source}: {exc}") from None


def _vector(value: Any, where: str) -> list[float]:
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise FormationError(f"{where}: expected [x, y, z], got {value!r}")
    if len(value) != 3:
        raise FormationError(f"{where}: expected 3 numbers [x, y, z], got {len(value)}: {list(value)!r}")
    out = []
    for v in value:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.number)):
            raise FormationError(f"{where}: expected numbers [x, y, z], got {list(value)!r}")
        if not math.isfinite(float(v)):
            raise FormationError(f"{where}: expected finite numbers, got {list(value)!r}")
        out.append(float(v))
    return out


def _from_dict(cls: type[Formation], d: Mapping[str, Any]) -> Formation:
    if not isinstance(d, Mapping):
        raise FormationError(f"expected a table with a [[drone]] array, got {type(d).__name__}")
    for key in d:
        if key not in _TOP_KEYS:
            raise FormationError(f"unknown top-level key {key!r} (valid: {', '.join(_TOP_KEYS)})")
    description = d.get("description", "")
    if not isinstance(description, str):
        raise FormationError(f"description: expected a string, got {description!r}")
    drones = d.get("drone")
    if drones is None:
        raise FormationError("no [[drone]] entries")
    if not isinstance(drones, (list, tuple)) or not drones:
        raise FormationError(f"drone: expected a non-empty array of tables [[drone]], got {drones!r}")

    names: list[str] = []
    leader_names: list[str | None] = []
    offsets: list[list[float]] = []
    initial: list[list[float]] = []
    own_gains: list[dict | None] = []
    seen: dict[str, int] = {}
    for k, entry in enumerate(drones):
        label = f"drone #{k + 1}"
        if not isinstance(entry, Mapping):
            raise FormationError(f"{label}: expected a table, got {entry!r}")
        name = entry.get("name")
        if name is None:
            raise FormationError(f"{label}: name: missing")
        if not isinstance(name, str) or not name.strip():
            raise FormationError(f"{label}: name: expected a non-empty string, got {name!r}")
        label = f"drone {name!r}"
        if name in seen:
            raise FormationError(f"{label}: name: duplicate (drones #{seen[name] + 1} and #{k + 1})")
        seen[name] = k
        for key in entry:
            if key not in _DRONE_KEYS:
                raise FormationError(f"{label}: unknown key {key!r} (valid: {', '.join(_DRONE_KEYS)})")
        if "initial_position_m" not in entry:
            raise FormationError(f"{label}: initial_position_m: missing")
        initial.append(_vector(entry["initial_position_m"], f"{label}: initial_position_m"))
        lead = entry.get("leader")
        if lead is None:
            if "offset_m" in entry:
                raise FormationError(
                    f"{label}: offset_m: given for a drone without a leader (the root has no offset)"
                )
            offsets.append([0.0, 0.0, 0.0])
        else:
            if not isinstance(lead, str):
                raise FormationError(f"{label}: leader: expected a drone name, got {lead!r}")
            if "offset_m" not in entry:
                raise FormationError(f"{label}: offset_m: missing (a drone with a leader needs one)")
            offsets.append(_vector(entry["offset_m"], f"{label}: offset_m"))
        leader_names.append(lead)
        g = entry.get("gains")
        own_gains.append(None if g is None else _check_gains(g, f"{label}: gains"))
        names.append(name)

    leader = []
    for name, lead in zip(names, leader_names):
        if lead is None:
            leader.append(-1)
        elif lead not in seen:
            raise FormationError(f"drone {name!r}: leader {lead!r} is not a drone in this formation")
        else:
            leader.append(seen[lead])

    tree = cls(names=tuple(names), leader=leader, offset_m=offsets, initial_position_m=initial,
               gains=tuple(own_gains), description=description)

    levels = d.get("levels")
    if levels is None:
        return tree
    if not isinstance(levels, Mapping):
        raise FormationError(f"levels: expected tables [levels.N], got {levels!r}")
    level_gains: dict[int, dict] = {}
    for key, table in levels.items():
        try:
            number = int(key)
            if str(number) != str(key).strip() or number < 1:
                raise ValueError
        except ValueError:
            raise FormationError(
                f"levels: unknown key {key!r} (expected a level number 1..{tree.depth}, e.g. [levels.2])"
            ) from None
        if number > tree.depth:
            raise FormationError(
                f"levels.{key}: no drone is at level {number} (this formation has levels 1..{tree.depth})"
            )
        level_gains[number] = _check_gains(table, f"levels.{key}")
    merged: list[dict | None] = []
    for i in range(tree.n_drones):
        lv = level_gains.get(int(tree.level[i]))
        if lv is None and own_gains[i] is None:
            merged.append(None)
        else:
            merged.append({**(lv or {}), **(own_gains[i] or {})})
    return cls(names=tree.names, leader=tree.leader, offset_m=tree.offset_m,
               initial_position_m=tree.initial_position_m, gains=tuple(merged), description=description)


# ---------------------------------------------------------------------- files
def load_formation(path: str | Path) -> Formation:
    """Load a formation from a TOML file.

    Parameters
    ----------
    path : str or Path
        File in the format of the module docstring.

    Returns
    -------
    Formation
        The validated formation.

    Raises
    ------
    FormationError
        If the file is missing, unreadable, not valid TOML or not a valid formation; the one-line
        message starts with the path.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "f.toml")
    >>> _ = save_formation(chain_formation(3), p)
    >>> load_formation(p).names
    ('d0', 'd1', 'd2')
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise FormationError(f"{p}: formation file not found") from None
    except tomllib.TOMLDecodeError as exc:
        message = " ".join(str(exc).split())
        raise FormationError(f"{p}: invalid TOML: {message}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormationError(f"{p}: cannot read formation file: {' '.join(str(exc).split())}") from None
    return Formation.from_dict(data, source=str(p))


def save_formation(formation: Formation, path: str | Path) -> Path:
    """Write a formation to a TOML file that :func:`load_formation` reads back exactly.

    Parameters
    ----------
    formation : Formation
        The formation.
    path : str or Path
        Output file (parent directories are created).

    Returns
    -------
    Path
        The path written.

    Examples
    --------
    >>> import tempfile, os
    >>> p = save_formation(paper_formation(), os.path.join(tempfile.mkdtemp(), "paper.toml"))
    >>> load_formation(p).names == paper_formation().names
    True
    """
    import tomli_w

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(tomli_w.dumps(formation.to_dict()), encoding="utf-8")
    return p


def neighbour_pairs(formation: Formation) -> list[tuple[int, int]]:
    """Pairs of drones whose distance matters: leader-follower edges and siblings (same leader).

    Parameters
    ----------
    formation : Formation
        The formation.

    Returns
    -------
    list of (int, int)
        Sorted, unique pairs ``(i, j)`` with ``i < j`` in formation order.

    Examples
    --------
    >>> neighbour_pairs(chain_formation(3))
    [(0, 1), (1, 2)]
    """
    pairs: set[tuple[int, int]] = set()
    for i in range(formation.n_drones):
        j = int(formation.leader[i])
        if j >= 0:
            pairs.add((min(i, j), max(i, j)))
        kids = formation.children(i)
        for a in range(len(kids)):
            for b in range(a + 1, len(kids)):
                pairs.add((min(kids[a], kids[b]), max(kids[a], kids[b])))
    return sorted(pairs)


# ---------------------------------------------------------------------- paper
def paper_formation() -> Formation:
    """The formation of the paper: ten drones L, f1..f9 in four levels (Table 2, NOTES.md).

    ::

        L ── f1 ── f3, f4, f5   (offsets +1, +2, +3 in x)
         │         f4 ── f8     (+2)
         └── f2 ── f6, f7       (-1, -2)
                   f6 ── f9     (-2)

    Returns
    -------
    Formation
        Initial positions of Table 2 with z = 0.

    Examples
    --------
    >>> paper_formation().level.tolist()
    [1, 2, 2, 3, 3, 3, 3, 3, 4, 4]
    """
    tree = [  # name, leader, x offset, initial x (Table 2)
        ("L", None, 0.0, 0.0),
        ("f1", "L", 1.0, 1.0),
        ("f2", "L", -1.0, -1.0),
        ("f3", "f1", 1.0, 2.0),
        ("f4", "f1", 2.0, 3.0),
        ("f5", "f1", 3.0, 4.0),
        ("f6", "f2", -1.0, -2.0),
        ("f7", "f2", -2.0, -3.0),
        ("f8", "f4", 2.0, 5.0),
        ("f9", "f6", -2.0, -4.0),
    ]
    names = tuple(row[0] for row in tree)
    return Formation(
        names=names,
        leader=[-1 if lead is None else names.index(lead) for _, lead, _, _ in tree],
        offset_m=[[dx, 0.0, 0.0] for _, _, dx, _ in tree],
        initial_position_m=[[x0, 0.0, 0.0] for _, _, _, x0 in tree],
        description="Formation of the paper (Table 2): L, f1..f9 in four levels",
    )


# ---------------------------------------------------------------------- generators
def _check_shape_args(n_drones: Any, spacing_m: Any) -> None:
    if isinstance(n_drones, bool) or not isinstance(n_drones, (int, np.integer)) or n_drones < 1:
        raise FormationError(f"n_drones: expected an integer >= 1, got {n_drones!r}")
    if (
        isinstance(spacing_m, bool)
        or not isinstance(spacing_m, (int, float, np.number))
        or not math.isfinite(float(spacing_m))
        or spacing_m <= 0
    ):
        raise FormationError(f"spacing_m: expected a finite number > 0, got {spacing_m!r}")


def _from_offsets(leader: Sequence[int], offsets: np.ndarray, description: str) -> Formation:
    """A generated formation whose initial positions are its nominal positions (root at the origin)."""
    n = len(leader)
    width = len(str(n - 1))
    names = tuple(f"d{i:0{width}d}" if n > 10 else f"d{i}" for i in range(n))
    draft = Formation(
        names=names,
        leader=leader,
        offset_m=offsets,
        initial_position_m=np.arange(3 * n, dtype=float).reshape(n, 3),  # placeholder, unique
    )
    return Formation(
        names=names,
        leader=draft.leader,
        offset_m=draft.offset_m,
        initial_position_m=draft.nominal_position_m(),
        description=description,
    )


def tree_formation(n_drones: int, *, branching: int = 3, spacing_m: float = 1.0) -> Formation:
    """A breadth-first tree: drone ``i`` leads drones ``branching*i + 1 .. branching*i + branching``.

    Each level flies one row (``spacing_m``) further back in x; along y the followers of a drone are
    spread around it, parents centred over their followers, leaves ``spacing_m`` apart (a tidy tree
    layout). Any two drones are at least ``spacing_m`` apart, so no two share a nominal position.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    branching : int, optional
        Followers per leader (>= 1).
    spacing_m : float, optional
        Row and column spacing [m] (> 0).

    Returns
    -------
    Formation
        Drones ``d0`` (root) ... in breadth-first order; initial = nominal positions, root at the origin.

    Examples
    --------
    >>> f = tree_formation(4, branching=3)
    >>> f.offset_m[1:].tolist()
    [[-1.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    if isinstance(branching, bool) or not isinstance(branching, (int, np.integer)) or branching < 1:
        raise FormationError(f"branching: expected an integer >= 1, got {branching!r}")
    n, b = int(n_drones), int(branching)
    leader = [-1] + [(i - 1) // b for i in range(1, n)]
    kids = [list(range(b * i + 1, min(b * i + b, n - 1) + 1)) for i in range(n)]
    # Tidy layout in y slots: leaves take consecutive slots in depth-first order; a leader sits at
    # the mid-point of its first and last follower, so it lies inside its subtree's slot interval and
    # two drones of the same level (disjoint subtrees) are at least one slot apart.
    slot = np.zeros(n)
    next_leaf = 0
    stack: list[tuple[int, bool]] = [(0, False)]
    while stack:
        i, done = stack.pop()
        if not kids[i]:
            slot[i] = next_leaf
            next_leaf += 1
        elif done:
            slot[i] = 0.5 * (slot[kids[i][0]] + slot[kids[i][-1]])
        else:
            stack.append((i, True))
            stack.extend((c, False) for c in reversed(kids[i]))
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i] = (-spacing_m, (slot[i] - slot[leader[i]]) * spacing_m, 0.0)
    return _from_offsets(leader, offsets, f"tree of {n} drones, branching {b}, spacing {spacing_m} m")


def chain_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A chain: every drone follows the previous one at ``-spacing_m`` in x.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Distance between consecutive drones [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin; ``n_drones`` levels.

    Examples
    --------
    >>> chain_formation(3).initial_position_m[:, 0].tolist()
    [0.0, -1.0, -2.0]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    offsets = np.zeros((n, 3))
    offsets[1:, 0] = -spacing_m
    return _from_offsets([-1] + list(range(n - 1)), offsets,
                         f"chain of {n} drones, spacing {spacing_m} m")


def vee_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A vee: two chains from the root, going back-left (+y) and back-right (-y).

    Drones alternate between the arms: ``d1`` heads the left arm at ``(-s, +s, 0)`` from the root,
    ``d2`` the right arm at ``(-s, -s, 0)``, ``d3`` follows ``d1``, ``d4`` follows ``d2``, ...

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Step back and sideways between consecutive drones of an arm [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin.

    Examples
    --------
    >>> vee_formation(5).initial_position_m[:, :2].tolist()
    [[0.0, 0.0], [-1.0, 1.0], [-1.0, -1.0], [-2.0, 2.0], [-2.0, -2.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    leader = [-1] + [0 if i <= 2 else i - 2 for i in range(1, n)]
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i] = (-spacing_m, spacing_m if i % 2 else -spacing_m, 0.0)
    return _from_offsets(leader, offsets, f"vee of {n} drones, spacing {spacing_m} m")


def line_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A line along x: every drone follows the root, at ``+s, -s, +2s, -2s, ...`` in x.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Distance between neighbours on the line [m] (> 0).

    Returns
    -------
    Formation
        Two levels (one if ``n_drones == 1``).

    Examples
    --------
    >>> line_formation(5).offset_m[:, 0].tolist()
    [0.0, 1.0, -1.0, 2.0, -2.0]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        offsets[i, 0] = ((i + 1) // 2) * spacing_m * (1 if i % 2 else -1)
    return _from_offsets([-1] + [0] * (n - 1), offsets, f"line of {n} drones, spacing {spacing_m} m")


def grid_formation(n_drones: int, *, spacing_m: float = 1.0) -> Formation:
    """A grid of ``ceil(sqrt(n))`` columns, root at the front-left corner, rows chained.

    The first drone of each row follows the first drone of the row in front (``-s`` in x); within a
    row each drone follows its left neighbour (``-s`` in y, to the right). The last row may be partial.

    Parameters
    ----------
    n_drones : int
        Number of drones (>= 1).
    spacing_m : float, optional
        Grid spacing [m] (> 0).

    Returns
    -------
    Formation
        Root ``d0`` at the origin.

    Examples
    --------
    >>> grid_formation(4).initial_position_m[:, :2].tolist()
    [[0.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [-1.0, -1.0]]
    """
    _check_shape_args(n_drones, spacing_m)
    n = int(n_drones)
    cols = math.isqrt(n - 1) + 1 if n > 1 else 1
    leader = [-1]
    offsets = np.zeros((n, 3))
    for i in range(1, n):
        row, col = divmod(i, cols)
        if col == 0:
            leader.append(i - cols)
            offsets[i, 0] = -spacing_m
        else:
            leader.append(i - 1)
            offsets[i, 1] = -spacing_m
    return _from_offsets(leader, offsets,
                         f"grid of {n} drones, {cols} columns, spacing {spacing_m} m")


#: Formation generators by the shape names users type.
FORMATION_SHAPES: dict[str, Callable[..., Formation]] = {
    "tree": tree_formation,
    "chain": chain_formation,
    "vee": vee_formation,
    "line": line_formation,
    "grid": grid_formation,
}


def generate_formation(shape: str, n_drones: int, *, branching: int = 3, spacing_m: float = 1.0) -> Formation:
    """Generate a formation of a named shape (a key of :data:`FORMATION_SHAPES`).

    Parameters
    ----------
    shape : {"tree", "chain", "vee", "line", "grid"}
        Shape name.
    n_drones : int
        Number of drones (>= 1).
    branching : int, optional
        Followers per leader; used by ``"tree"`` only.
    spacing_m : float, optional
        Spacing [m] (> 0).

    Returns
    -------
    Formation
        Initial positions equal to the nominal positions with the root at the origin, z = 0.

    Raises
    ------
    FormationError
        For an unknown shape (the message lists the valid ones), ``n_drones < 1`` or ``spacing_m <= 0``.

    Examples
    --------
    >>> generate_formation("vee", 7).depth
    4
    """
    make = FORMATION_SHAPES.get(shape)
    if make is None:
        raise FormationError(f"shape: unknown formation shape {shape!r} (valid: {', '.join(FORMATION_SHAPES)})")
    if shape == "tree":
        return make(n_drones, branching=branching, spacing_m=spacing_m)
    return make(n_drones, spacing_m=spacing_m)


# ---------------------------------------------------------------------- display
def _fmt_vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(c):+g}" if c != 0 else "0" for c in v) + ")"


def format_formation(formation: Formation) -> str:
    """A human-readable tree of the formation (levels, leaders, offsets, initial positions, gains).

    Parameters
    ----------
    formation : Formation
        The formation.

    Returns
    -------
    str
        Several lines, one per drone, drawn as a tree.

    Examples
    --------
    >>> print(format_formation(chain_formation(2)))  # doctest: +NORMALIZE_WHITESPACE
    2 drones, 2 levels: chain of 2 drones, spacing 1.0 m
    d0       level 1  root                initial (0, 0, 0)
    └── d1   level 2  offset (-1, 0, 0)   initial (-1, 0, 0)
    """
    f = formation
    lines = []
    rows: list[tuple[str, int]] = []
    stack: list[tuple[int, str, str]] = [(f.root, "", "")]
    while stack:
        i, head, tail = stack.pop()
        rows.append((head + f.names[i], i))
        kids = f.children(i)
        for k in reversed(range(len(kids))):
            last = k == len(kids) - 1
            stack.append((kids[k], tail + ("└── " if last else "├── "), tail + ("    " if last else "│   ")))
    width = max(len(label) for label, _ in rows) + 3
    what = [("root" if f.leader[i] < 0 else f"offset {_fmt_vec(f.offset_m[i])}") for _, i in rows]
    wwidth = max(len(w) for w in what) + 3
    header = f"{f.n_drones} drone{'s' if f.n_drones != 1 else ''}, {f.depth} level{'s' if f.depth != 1 else ''}"
    if f.description:
        header += f": {f.description}"
    lines.append(header)
    for (label, i), w in zip(rows, what):
        line = f"{label:<{width}}level {int(f.level[i])}  {w:<{wwidth}}initial {_fmt_vec(f.initial_position_m[i])}"
        if f.gains[i]:
            line += "  gains " + ", ".join(f"{k}={v}" for k, v in f.gains[i].items())
        lines.append(line.rstrip())
    return "\n".join(lines)


def plot_formation(formation: Formation, ax: Any = None, *, nominal: bool = False,
                   max_labels: int = 60) -> Any:
    """Top view (x, y) of the formation: drones coloured by level, leader -> follower links, names.

    The paper's world frame (x, y, z up) is left-handed (NOTES.md), so seen from above y points
    down the page when x points right: the y axis is drawn inverted, so that the picture is not
    mirrored. Links are one line collection (10 000 drones draw in under 2 s); names are
    written for formations of at most ``max_labels`` drones. Very elongated formations (an extent
    ratio above 10) are drawn with unequal axis scales, and the title says so.

    Parameters
    ----------
    formation : Formation
        The formation.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure is made when None.
    nominal : bool, optional
        Draw the nominal positions (root at the origin) instead of the initial positions.
    max_labels : int, optional
        Largest formation whose drones are named, and whose links are drawn as arrows.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> ax = plot_formation(paper_formation())
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 6))
    f = formation
    pos = f.nominal_position_m() if nominal else f.initial_position_m
    small = f.n_drones <= max_labels
    followers = np.flatnonzero(f.leader >= 0)
    if small:
        for i in followers:
            ax.annotate("", xy=pos[i, :2], xytext=pos[f.leader[i], :2],
                        arrowprops={"arrowstyle": "->", "color": "0.4", "shrinkA": 4, "shrinkB": 4})
    elif followers.size:
        segments = np.stack([pos[f.leader[followers], :2], pos[followers, :2]], axis=1)
        ax.add_collection(LineCollection(segments, colors="0.6", linewidths=0.4, zorder=1))
    points = ax.scatter(pos[:, 0], pos[:, 1], c=f.level, cmap="viridis", zorder=3,
                        s=20 if small else max(1.0, 2000.0 / f.n_drones))
    if f.depth > 1:
        ax.figure.colorbar(points, ax=ax, label="level")
    if small:
        for i in range(f.n_drones):
            ax.annotate(f.names[i], pos[i, :2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (axis inverted: the paper's frame is left-handed)")
    span = np.ptp(pos[:, :2], axis=0)
    elongated = f.n_drones > 1 and max(span) > 10.0 * max(min(span), 1e-9)
    if not elongated:
        ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.invert_yaxis()
    title = f"{'nominal' if nominal else 'initial'} positions of {f.n_drones} drones, leader → follower"
    ax.set_title(title + (" (axes not to scale)" if elongated else ""), fontsize=10)
    return ax
