"""Tests of hiform.formation: the paper's tree, TOML files, validation messages, generators."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.distance import pdist

from hiform.errors import FormationError
from hiform.formation import (
    FORMATION_SHAPES,
    Formation,
    chain_formation,
    format_formation,
    generate_formation,
    grid_formation,
    line_formation,
    load_formation,
    neighbour_pairs,
    paper_formation,
    plot_formation,
    save_formation,
    tree_formation,
    vee_formation,
)

# Generated and random formations reach offsets of hundreds of metres, which hiform warns about
# (HiformWarning); the warning itself is tested with pytest.warns, which sees it all the same.
pytestmark = pytest.mark.filterwarnings("ignore::hiform.errors.HiformWarning")

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "hiform" / "examples"
PAPER_NAMES = ("L", "f1", "f2", "f3", "f4", "f5", "f6", "f7", "f8", "f9")


def assert_same_formation(a: Formation, b: Formation) -> None:
    assert a.names == b.names
    assert_array_equal(a.leader, b.leader)
    assert_array_equal(a.offset_m, b.offset_m)
    assert_array_equal(a.initial_position_m, b.initial_position_m)
    assert a.gains == b.gains
    assert_array_equal(a.level, b.level)


# ---------------------------------------------------------------------- the paper
def test_paper_formation_levels():
    f = paper_formation()
    assert f.names == PAPER_NAMES
    level = dict(zip(f.names, f.level.tolist()))
    assert level == {"L": 1, "f1": 2, "f2": 2, "f3": 3, "f4": 3, "f5": 3, "f6": 3, "f7": 3, "f8": 4, "f9": 4}
    assert f.depth == 4
    assert f.root == 0
    assert f.n_drones == 10
    assert f.children(f.index("f1")) == tuple(f.index(n) for n in ("f3", "f4", "f5"))
    assert f.children(f.index("f4")) == (f.index("f8"),)
    assert f.leader[f.index("f9")] == f.index("f6")


def test_paper_formation_nominal_positions_match_table2():
    f = paper_formation()
    x_table2 = [0, 1, -1, 2, 3, 4, -2, -3, 5, -4]
    expected = np.column_stack([x_table2, np.zeros(10), np.zeros(10)]).astype(float)
    assert_allclose(f.nominal_position_m(), expected, rtol=0, atol=1e-15)
    assert_allclose(f.initial_position_m, expected, rtol=0, atol=0)
    assert_allclose(f.nominal_position_m([1.0, 2.0, 3.0]), expected + [1.0, 2.0, 3.0], rtol=0, atol=1e-15)


def test_order_puts_leaders_first():
    f = paper_formation()
    position = {int(i): k for k, i in enumerate(f.order)}
    assert sorted(position) == list(range(10))
    for i in range(10):
        if f.leader[i] >= 0:
            assert position[int(f.leader[i])] < position[i]


def test_arrays_are_read_only():
    f = paper_formation()
    for array in (f.leader, f.offset_m, f.initial_position_m, f.level, f.order):
        with pytest.raises(ValueError):
            array[0] = 7
    assert f.leader.dtype == np.int64


def test_index_unknown_name_is_clear():
    with pytest.raises(KeyError, match="no drone named 'f99'"):
        paper_formation().index("f99")


def test_translated_shifts_initial_positions_only():
    f = paper_formation()
    g = f.translated([1.0, -2.0, 0.5])
    assert_allclose(g.initial_position_m - f.initial_position_m, np.tile([1.0, -2.0, 0.5], (10, 1)),
                    rtol=0, atol=1e-15)
    assert_array_equal(g.offset_m, f.offset_m)
    assert_array_equal(g.leader, f.leader)


def test_neighbour_pairs_paper():
    names = PAPER_NAMES
    pairs = {(names[i], names[j]) for i, j in neighbour_pairs(paper_formation())}
    edges = {("L", "f1"), ("L", "f2"), ("f1", "f3"), ("f1", "f4"), ("f1", "f5"), ("f4", "f8"),
             ("f2", "f6"), ("f2", "f7"), ("f6", "f9")}
    siblings = {("f1", "f2"), ("f3", "f4"), ("f3", "f5"), ("f4", "f5"), ("f6", "f7")}
    assert pairs == edges | siblings
    raw = neighbour_pairs(paper_formation())
    assert raw == sorted(raw) and all(i < j for i, j in raw)


@pytest.mark.parametrize("shape", sorted(FORMATION_SHAPES))
def test_neighbour_pairs_of_a_formation_equal_those_of_its_leader_array(shape):
    from hiform import metrics

    assert metrics.neighbour_pairs is neighbour_pairs  # one implementation
    f = generate_formation(shape, 40, branching=2)
    pairs = neighbour_pairs(f)
    assert pairs == neighbour_pairs(f.leader) == neighbour_pairs(f.leader.tolist())
    # the same definition, written out: edges and pairs of followers of the same leader
    expected = {tuple(sorted((i, int(f.leader[i])))) for i in range(f.n_drones) if f.leader[i] >= 0}
    expected |= {(a, b) for i in range(f.n_drones) for a in f.children(i) for b in f.children(i) if a < b}
    assert pairs == sorted(expected)
    # a forest (several roots, as a batch) works from its leader array
    n = f.n_drones
    forest = np.r_[f.leader, np.where(f.leader >= 0, f.leader + n, -1)]
    assert neighbour_pairs(forest) == pairs + [(i + n, j + n) for i, j in pairs]


def test_example_paper_file_equals_paper_formation():
    assert_same_formation(load_formation(EXAMPLES / "paper_formation.toml"), paper_formation())


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_file_loads_and_round_trips(path, tmp_path):
    f = load_formation(path)
    assert_same_formation(load_formation(save_formation(f, tmp_path / "out.toml")), f)
    assert format_formation(f).count("\n") == f.n_drones


def test_per_level_gains_merge():
    f = load_formation(EXAMPLES / "per_level_gains.toml")
    f8, f9, f1 = (f.gains[f.index(n)] for n in ("f8", "f9", "f1"))
    assert f9["x_P"] == -0.3 and f9["z_D"] == 5.0  # level 4 table
    assert f8["x_P"] == -0.25 and f8["z_D"] == 6.0 and f8["y_D"] == 0.3  # own table over level 4
    assert f1["y_lead"] is True and f1["x_lead"] is False
    assert paper_formation().gains == (None,) * 10


# ---------------------------------------------------------------------- validation of files
def _drone(name, initial, leader=None, offset=None, **extra):
    d = {"name": name, "initial_position_m": list(initial)}
    if leader is not None:
        d["leader"] = leader
    if offset is not None:
        d["offset_m"] = list(offset)
    d.update(extra)
    return d


def _paper_dict():
    return paper_formation().to_dict()


def _write(tmp_path, data) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def _load_error(tmp_path, data) -> str:
    path = _write(tmp_path, data)
    with pytest.raises(FormationError) as info:
        load_formation(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    return message


def _mutate(fn):
    d = _paper_dict()
    fn(d)
    return d


def _drone_of(d, name):
    return next(x for x in d["drone"] if x["name"] == name)


CASES = {
    "unknown leader": (lambda d: _drone_of(d, "f3").update(leader="f99"),
                       ["drone 'f3'", "leader 'f99' is not a drone"]),
    "missing name": (lambda d: _drone_of(d, "f3").pop("name"), ["drone #4", "name", "missing"]),
    "empty name": (lambda d: _drone_of(d, "f3").update(name=""), ["drone #4", "name"]),
    "non-string name": (lambda d: _drone_of(d, "f3").update(name=3), ["drone #4", "name"]),
    "duplicate name": (lambda d: _drone_of(d, "f3").update(name="f2"), ["drone 'f2'", "name", "duplicate"]),
    "missing initial": (lambda d: _drone_of(d, "f5").pop("initial_position_m"),
                        ["drone 'f5'", "initial_position_m", "missing"]),
    "missing offset": (lambda d: _drone_of(d, "f5").pop("offset_m"), ["drone 'f5'", "offset_m", "missing"]),
    "root with offset": (lambda d: _drone_of(d, "L").update(offset_m=[0.0, 0.0, 0.0]),
                         ["drone 'L'", "offset_m", "root"]),
    "two roots": (lambda d: [_drone_of(d, "f7").pop(k) for k in ("leader", "offset_m")],
                  ["exactly one root", "without a leader", "'L'", "'f7'"]),
    "no root": (lambda d: _drone_of(d, "L").update(leader="f9", offset_m=[1.0, 0.0, 0.0]),
                ["exactly one root", "got 0", "cycle", "'L'", "'f9'"]),
    "self leader": (lambda d: _drone_of(d, "f4").update(leader="f4"), ["drone 'f4'", "leader", "itself"]),
    "cycle": (lambda d: [_drone_of(d, "f3").update(leader="f8"), _drone_of(d, "f4").update(leader="f3")],
              ["drone 'f", "leader", "cycle", "'f3'", "'f4'", "'f8'"]),
    "short vector": (lambda d: _drone_of(d, "f6").update(offset_m=[1.0, 2.0]),
                     ["drone 'f6'", "offset_m", "3 numbers"]),
    "long vector": (lambda d: _drone_of(d, "f6").update(initial_position_m=[1.0, 2.0, 3.0, 4.0]),
                    ["drone 'f6'", "initial_position_m", "3 numbers"]),
    "non-numeric": (lambda d: _drone_of(d, "f6").update(offset_m=[1.0, "a", 0.0]),
                    ["drone 'f6'", "offset_m", "numbers"]),
    "boolean in vector": (lambda d: _drone_of(d, "f6").update(offset_m=[1.0, True, 0.0]),
                          ["drone 'f6'", "offset_m", "numbers"]),
    "nan": (lambda d: _drone_of(d, "f7").update(initial_position_m=[float("nan"), 0.0, 0.0]),
            ["drone 'f7'", "initial_position_m", "finite"]),
    "inf": (lambda d: _drone_of(d, "f7").update(offset_m=[float("inf"), 0.0, 0.0]),
            ["drone 'f7'", "offset_m", "finite"]),
    "vector not a list": (lambda d: _drone_of(d, "f7").update(offset_m=1.0), ["drone 'f7'", "offset_m"]),
    "same start": (lambda d: _drone_of(d, "f9").update(initial_position_m=[2.0, 0.0, 0.0]),
                   ["drone 'f9'", "initial_position_m", "'f3'", "same"]),
    "unknown top key": (lambda d: d.update(colour="red"), ["unknown top-level key 'colour'"]),
    "unknown drone key": (lambda d: _drone_of(d, "f2").update(ofset_m=[1.0, 0.0, 0.0]),
                          ["drone 'f2'", "unknown key 'ofset_m'"]),
    "unknown gain key": (lambda d: _drone_of(d, "f2").update(gains={"x_p": 1.0}),
                         ["drone 'f2'", "gains", "unknown gain 'x_p'"]),
    "gain not a number": (lambda d: _drone_of(d, "f2").update(gains={"x_P": "fast"}),
                          ["drone 'f2'", "gains", "x_P", "number"]),
    "gain bool for number": (lambda d: _drone_of(d, "f2").update(gains={"z_D": True}),
                             ["drone 'f2'", "gains", "z_D", "number"]),
    "gain not finite": (lambda d: _drone_of(d, "f2").update(gains={"K_T": float("inf")}),
                        ["drone 'f2'", "gains", "K_T", "finite"]),
    "lead not bool": (lambda d: _drone_of(d, "f2").update(gains={"x_lead": 1}),
                      ["drone 'f2'", "gains", "x_lead", "true or false"]),
    "unknown level gain": (lambda d: d.update(levels={"3": {"q_P": 1.0}}), ["levels.3", "unknown gain 'q_P'"]),
    "level not a number": (lambda d: d.update(levels={"three": {"x_P": 1.0}}), ["levels", "'three'"]),
    "level too deep": (lambda d: d.update(levels={"7": {"x_P": 1.0}}), ["levels.7", "level 7", "1..4"]),
    "no drones": (lambda d: d.pop("drone"), ["no [[drone]]"]),
    "leader not a string": (lambda d: _drone_of(d, "f8").update(leader=4), ["drone 'f8'", "leader"]),
    "K factor zero": (lambda d: _drone_of(d, "f3").update(gains={"K_T": 0.0}),
                      ["drone 'f3'", "gains", "K_T", "> 0"]),
    "K factor negative in a level": (lambda d: d.update(levels={"2": {"K_My": -1.0}}),
                                     ["levels.2", "K_My", "> 0"]),
    "gains not a table": (lambda d: _drone_of(d, "f4").update(gains=3.0), ["drone 'f4'", "gains", "table"]),
    "level gains not a table": (lambda d: d.update(levels={"2": 1.0}), ["levels.2", "table"]),
    "levels not a table": (lambda d: d.update(levels=[1, 2]), ["levels", "expected tables"]),
    "description not a string": (lambda d: d.update(description=3), ["description", "string"]),
    "drone not a table": (lambda d: d["drone"].append(5), ["drone #11", "expected a table"]),
    "empty drone array": (lambda d: d.update(drone=[]), ["drone", "non-empty array"]),
    "missing initial of the root": (lambda d: _drone_of(d, "L").pop("initial_position_m"),
                                    ["drone 'L'", "initial_position_m", "missing"]),
    "non-finite number in initial": (
        lambda d: _drone_of(d, "f1").update(initial_position_m=[0.0, float("-inf"), 0.0]),
        ["drone 'f1'", "initial_position_m", "finite"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_invalid_file_message_names_file_drone_and_field(case, tmp_path):
    mutate, fragments = CASES[case]
    message = _load_error(tmp_path, _mutate(mutate))
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_toml_syntax_error_is_one_line_with_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('[[drone]]\nname = "L\ninitial_position_m = [0, 0, 0]\n', encoding="utf-8")
    with pytest.raises(FormationError, match=rf"^{re.escape(str(path))}: invalid TOML: .*line 2") as info:
        load_formation(path)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(FormationError, match="nope.toml: formation file not found"):
        load_formation(tmp_path / "nope.toml")


def test_from_dict_default_source():
    with pytest.raises(FormationError, match=r"^<dict>: drone 'a': leader 'zz' is not a drone"):
        Formation.from_dict({"drone": [_drone("L", [0, 0, 0]), _drone("a", [1, 0, 0], "zz", [1, 0, 0])]})


# ---------------------------------------------------------------------- validation of the object
def _ok_kwargs():
    return dict(names=("L", "a", "b"), leader=[-1, 0, 1],
                offset_m=[[0, 0, 0], [-1, 0, 0], [-1, 0, 0]],
                initial_position_m=[[0, 0, 0], [-1, 0, 0], [-2, 0, 0]])


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ({"names": ("L", "a")}, r"leader: expected shape \(2,\)"),
        ({"names": ("L", "a", "a")}, r"drone 'a': name: duplicate"),
        ({"names": ("L", "", "b")}, r"drone #2: name"),
        ({"leader": [-1, 0, 5]}, r"drone 'b': leader: index 5"),
        ({"leader": [-1, 0, -3]}, r"drone 'b': leader: index -3"),
        ({"leader": [-1, 0.5, 1]}, r"leader: expected integer"),
        ({"leader": [-1, -1, 1]}, r"exactly one root.*'L', 'a'"),
        ({"leader": [-1, 2, 1]}, r"leader: cycle of leaders 'a' -> 'b' -> 'a'"),
        ({"leader": [-1, 1, 0]}, r"drone 'a': leader: a drone cannot lead itself"),
        ({"offset_m": [[0, 0, 0], [-1, 0, 0]]}, r"offset_m: expected shape \(3, 3\)"),
        ({"offset_m": [[1, 0, 0], [-1, 0, 0], [-1, 0, 0]]}, r"drone 'L': offset_m: the root"),
        ({"initial_position_m": [[0, 0, 0], [0, 0, np.nan], [1, 1, 1]]}, r"drone 'a': initial_position_m: .*finite"),
        ({"initial_position_m": [[0, 0, 0], [-1, 0, 0], [-0.0, 0, 0]]}, r"drone 'b': initial_position_m: .*'L'"),
        ({"gains": (None, {"bogus": 1.0}, None)}, r"drone 'a': gains: unknown gain 'bogus'"),
        ({"gains": (None, None)}, r"gains: expected 3 entries"),
        ({"names": ()}, r"leader: expected shape|no drones"),
    ],
)
def test_constructor_validation(change, pattern):
    kwargs = _ok_kwargs() | change
    with pytest.raises(FormationError, match=pattern):
        Formation(**kwargs)


def test_constructor_accepts_valid_and_copies():
    offsets = np.array([[0, 0, 0], [-1, 0, 0], [-1, 0, 0]], dtype=float)
    kwargs = _ok_kwargs() | {"offset_m": offsets}
    f = Formation(**kwargs)
    offsets[1, 0] = 99.0
    assert f.offset_m[1, 0] == -1.0
    assert f.level.tolist() == [1, 2, 3] and f.gains == (None, None, None)


# ---------------------------------------------------------------------- generators
def _check_generated(f: Formation, n: int, spacing: float) -> None:
    assert f.n_drones == n
    assert len(set(f.names)) == n
    assert_allclose(f.initial_position_m, f.nominal_position_m(), rtol=0, atol=1e-9 * spacing * max(n, 1))
    assert_array_equal(f.initial_position_m[f.root], [0.0, 0.0, 0.0])
    assert np.all(f.initial_position_m[:, 2] == 0.0)
    if n > 1:
        assert pdist(f.nominal_position_m()).min() >= spacing * (1 - 1e-9)


@pytest.mark.parametrize("shape", sorted(FORMATION_SHAPES))
@pytest.mark.parametrize("n", [1, 2, 3, 7, 10, 11, 50, 101])
def test_generators_make_valid_formations(shape, n):
    _check_generated(generate_formation(shape, n, spacing_m=0.7), n, 0.7)


@pytest.mark.parametrize("branching", range(2, 11))
def test_tree_positions_unique_up_to_2000(branching):
    for n in (2000, 1999, 1 + branching + branching**2):
        f = tree_formation(n, branching=branching, spacing_m=1.0)
        _check_generated(f, n, 1.0)
        assert all(len(f.children(i)) <= branching for i in range(n))


def test_tree_is_breadth_first_and_spread_around_leader():
    f = tree_formation(13, branching=3)
    assert f.leader.tolist() == [-1, 0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    assert f.depth == 3
    assert_allclose(f.offset_m[:, 0], [0.0] + [-1.0] * 12, rtol=0, atol=0)
    for i in range(f.n_drones):  # each leader is centred over its followers in y
        kids = f.children(i)
        if kids:
            assert_allclose(f.offset_m[list(kids), 1].mean(), 0.0, rtol=0, atol=1e-12)


def test_shapes():
    assert chain_formation(4).depth == 4
    assert line_formation(5).depth == 2
    assert_allclose(line_formation(5).offset_m[:, 0], [0, 1, -1, 2, -2], rtol=0, atol=0)
    v = vee_formation(7)
    assert v.depth == 4
    assert np.all(v.initial_position_m[1::2, 1] > 0) and np.all(v.initial_position_m[2::2, 1] < 0)
    g = grid_formation(9)
    assert g.depth == 5
    assert sorted(map(tuple, g.initial_position_m[:, :2].tolist())) == sorted(
        (-float(r), -float(c)) for r in range(3) for c in range(3))


@pytest.mark.parametrize(
    ("args", "kwargs", "pattern"),
    [
        (("star", 5), {}, r"unknown formation shape 'star' \(valid: tree, chain, vee, line, grid\)"),
        (("tree", 0), {}, r"n_drones: expected an integer >= 1, got 0"),
        (("chain", 2.5), {}, r"n_drones"),
        (("line", 5), {"spacing_m": 0.0}, r"spacing_m: expected a finite number > 0"),
        (("vee", 5), {"spacing_m": -1.0}, r"spacing_m"),
        (("grid", 5), {"spacing_m": float("nan")}, r"spacing_m"),
        (("tree", 5), {"branching": 0}, r"branching"),
    ],
)
def test_generate_formation_errors(args, kwargs, pattern):
    with pytest.raises(FormationError, match=pattern):
        generate_formation(*args, **kwargs)


# ---------------------------------------------------------------------- display
def test_format_formation_shows_tree():
    text = format_formation(paper_formation())
    assert text.splitlines()[0].startswith("10 drones, 4 levels")
    assert "│   │   └── f8" in text
    assert "offset (+3, 0, 0)" in text


def test_plot_formation_draws_names():
    import matplotlib  # a core dependency: no skip

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax = plot_formation(paper_formation())
    assert {t.get_text() for t in ax.texts} >= set(PAPER_NAMES)
    plt.close(ax.figure)


# ---------------------------------------------------------------------- properties
FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@FAST
@given(
    shape=st.sampled_from(sorted(FORMATION_SHAPES)),
    n=st.integers(1, 200),
    branching=st.integers(2, 6),
    spacing=st.floats(min_value=1e-3, max_value=1e3, allow_nan=False),
)
def test_any_generated_formation_round_trips(tmp_path, shape, n, branching, spacing):
    f = generate_formation(shape, n, branching=branching, spacing_m=spacing)
    assert_same_formation(load_formation(save_formation(f, tmp_path / "f.toml")), f)


@st.composite
def random_trees(draw):
    n = draw(st.integers(1, 40))
    leader = [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]
    offsets = [[0.0, 0.0, 0.0]] + [draw(st.lists(finite, min_size=3, max_size=3)) for _ in range(1, n)]
    # unique initial positions: a distinct integer on x, random y, z
    xs = draw(st.permutations(range(n)))
    initial = [[float(xs[i]), draw(finite), draw(finite)] for i in range(n)]
    names = draw(st.lists(st.text(min_size=1, max_size=8).filter(str.strip), min_size=n, max_size=n,
                          unique=True))
    positive = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False)   # K factors must be > 0
    optional = {"x_P": finite, "z_D": finite, "K_T": positive}
    gains = [draw(st.none() | st.fixed_dictionaries({}, optional=optional)) for _ in range(n)]
    drones = []
    for i in range(n):
        d = _drone(names[i], initial[i])
        if leader[i] >= 0:
            d["leader"] = names[leader[i]]
            d["offset_m"] = offsets[i]
        if gains[i] is not None:
            d["gains"] = gains[i]
        drones.append(d)
    # shuffle file order: leaders need not come first in a file
    perm = draw(st.permutations(range(n)))
    return {"drone": [drones[k] for k in perm]}, leader, names, perm


@FAST
@given(random_trees())
def test_random_valid_trees_load(tmp_path, tree):
    data, leader, names, perm = tree
    f = load_formation(_write(tmp_path, data))
    assert f.names == tuple(names[k] for k in perm)
    for k, i in enumerate(perm):  # depth from the original parent array
        depth, j = 1, i
        while leader[j] >= 0:
            depth, j = depth + 1, leader[j]
        assert f.level[k] == depth
        expected_leader = -1 if leader[i] < 0 else names[leader[i]]
        assert (f.leader[k] == -1) if expected_leader == -1 else f.names[f.leader[k]] == expected_leader
    assert_same_formation(load_formation(save_formation(f, tmp_path / "again.toml")), f)


@FAST
@given(random_trees(), st.data())
def test_duplicate_name_is_rejected(tmp_path, tree, data):
    drones = tree[0]["drone"]
    if len(drones) < 2:
        return
    a, b = data.draw(st.lists(st.integers(0, len(drones) - 1), min_size=2, max_size=2, unique=True))
    drones[b]["name"] = drones[a]["name"]
    message = _load_error(tmp_path, tree[0])
    assert "duplicate" in message and repr(drones[a]["name"]) in message


@FAST
@given(random_trees(), st.data())
def test_root_following_a_descendant_is_a_cycle(tmp_path, tree, data):
    d, leader, names, _ = tree
    n = len(names)
    if n < 2:
        return
    i = data.draw(st.integers(1, n - 1))
    root = next(x for x in d["drone"] if "leader" not in x)
    root["leader"] = names[i]
    root["offset_m"] = [1.0, 0.0, 0.0]
    message = _load_error(tmp_path, d)
    assert "cycle" in message and repr(names[0]) in message and repr(names[i]) in message


def test_pickle_keeps_formation_validated_and_read_only():
    import pickle

    f = load_formation(EXAMPLES / "per_level_gains.toml")
    g = pickle.loads(pickle.dumps(f))
    assert_same_formation(g, f)
    assert g.description == f.description
    assert not g.offset_m.flags.writeable


def test_offsets_of_a_kilometre_are_warned_about_not_refused():
    from hiform.errors import HiformWarning

    with pytest.warns(HiformWarning, match=r"drone 'a': offset_m \[-1000.0, 0.0, 0.0\] is more than 100 m"):
        f = Formation(names=("L", "a"), leader=[-1, 0], offset_m=[[0, 0, 0], [-1000, 0, 0]],
                      initial_position_m=[[0, 0, 0], [-1000, 0, 0]])
    assert f.n_drones == 2


@pytest.mark.parametrize("make, n", [(tree_formation, 100_000_000), (chain_formation, 10**12),
                                     (grid_formation, 100_001), (vee_formation, 200_000), (line_formation, 10**6)])
def test_generators_refuse_more_than_the_cap_before_building(make, n):
    import time

    t0 = time.perf_counter()
    with pytest.raises(FormationError, match=r"drones is more than hiform takes \(100,000\)"):
        make(n)
    assert time.perf_counter() - t0 < 1.0


def test_a_formation_object_over_the_cap_is_refused(monkeypatch):
    import hiform.formation.tree as tree

    monkeypatch.setattr(tree, "MAX_DRONES", 3)
    with pytest.raises(FormationError, match=r"formation: 4 drones is more than hiform takes \(3\)"):
        Formation(names=("a", "b", "c", "d"), leader=[-1, 0, 0, 0], offset_m=np.zeros((4, 3)) + [1, 0, 0],
                  initial_position_m=np.arange(12.0).reshape(4, 3))


@pytest.mark.parametrize("table, words", [
    ({"timeout_s": "5"}, "timeout_s"),
    ({"latency_ms": "20"}, "latency_ms must be a number, got '20'"),
    ({"jitter_ms": "1"}, "jitter_ms must be a number"),
    ({"loss": "0.1"}, "loss must be a number"),
    ({"rate_hz": "100"}, "rate_hz must be a number"),
])
def test_numbers_in_a_network_table_are_numbers(table, words):
    from hiform.errors import ConfigError
    from hiform.network import network_from_table

    with pytest.raises(ConfigError, match=words):
        network_from_table(table, {})


def test_network_objects_take_numbers_only():
    from hiform.errors import ConfigError
    from hiform.network import Fault, LinkSettings, Network

    with pytest.raises(ConfigError, match="timeout_s"):
        Network(timeout_s="5")
    with pytest.raises(ConfigError, match="latency_s must be a number"):
        LinkSettings(latency_s="0.02")
    with pytest.raises(ConfigError, match="time_s must be a number"):
        Fault("f4", "8")
    assert Network(timeout_s=np.float64(2.0)).timeout_s == 2.0  # NumPy numbers are numbers
    assert LinkSettings(latency_s=np.float32(0.5)).latency_s == np.float32(0.5)
