"""The symbolic disk cache is data: a hostile or damaged entry runs no code, raises nothing and is
computed again, with one warning naming its file; every value the library stores reads back exactly."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from nsim_theory import cache_format as F
from nsim_theory import forms, shape_cache
from nsim_theory import numeric as N
from nsim_theory.bench.laws import clear_shape_caches
from nsim_theory.laws import Law
from nsim_theory.numeric import calibration, closed, edge, kernels, series

#: two laws whose first F_eff, energy and sup between them store an entry of every kind
LAWS = ("exp(50*x) - 1", "wlc")
KINDS = {"antiderivative", "closed", "edge-stable", "form-choice", "proof", "rewrites", "sup", "taylor"}
SIGMA = np.logspace(-4, 3, 15)


def run_laws() -> dict:
    """What the entries feed, in a process state with no shape in memory: F_eff (with its flags),
    the energy and sup f of each law."""
    clear_shape_caches()
    out = {}
    for text in LAWS:
        law = Law(text)
        res = N.evaluate(law, SIGMA, errors="flag")
        out[text] = (res.feff.tobytes(), res.ok.tobytes(), sp.srepr(law.energy), law.sigma_max)
    clear_shape_caches()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The values with the disk cache off, and a cache folder filled by one run (its files' bytes)."""
    with shape_cache.using(None):
        values = run_laws()
    folder = tmp_path_factory.mktemp("filled")
    with shape_cache.using(folder):
        assert run_laws() == values
    files = {p: p.read_bytes() for p in sorted(folder.rglob("*.json"))}
    assert {p.name.rsplit("-", 1)[0] for p in files} == KINDS
    return values, folder, files


@pytest.fixture
def cache(reference):
    """The filled cache folder in use, restored to its good files afterwards."""
    values, folder, files = reference
    with shape_cache.using(folder):
        yield values, files
    for extra in set(folder.rglob("*")) - set(files) - {p.parent for p in files}:
        extra.unlink()
    for path, data in files.items():
        path.write_bytes(data)


def kind_of(path: Path) -> str:
    return path.name.rsplit("-", 1)[0]


def entry(kind: str, payload, *, schema=shape_cache.SCHEMA, fmt=shape_cache.FORMAT, checksum=None) -> bytes:
    """An entry file with a correct checksum (who can write the folder can compute one)."""
    digest = checksum or hashlib.sha256(shape_cache.canonical(payload).encode()).hexdigest()
    return json.dumps({"format": fmt, "schema": schema, "kind": kind, "sha256": digest,
                       "payload": payload}).encode()


def replace_exprs(node, tree):
    """The payload with every expression replaced by ``tree``."""
    if isinstance(node, dict):
        if node.keys() == {"expr"}:
            return {"expr": tree}
        return {k: replace_exprs(v, tree) for k, v in node.items()}
    if isinstance(node, list):
        return [replace_exprs(v, tree) for v in node]
    return node


def warned_files(caplog) -> list[str]:
    records = [r for r in caplog.records if r.name == "nsim_theory.cache"]
    assert all(r.levelno == logging.WARNING for r in records)
    return sorted(r.getMessage().split(": ", 1)[0].removeprefix("symbolic cache entry ") for r in records)


def rerun_and_check(cache, caplog, damaged: dict[Path, bytes]) -> None:
    """Write the damaged files, run again: the values of the cache-off run, one warning per
    damaged file naming it, and each damaged file replaced by the good one."""
    values, files = cache
    for path, data in damaged.items():
        path.write_bytes(data)
    with caplog.at_level(logging.WARNING, logger="nsim_theory.cache"):
        assert run_laws() == values
    assert warned_files(caplog) == sorted(str(p) for p in damaged)
    for path in damaged:
        assert path.read_bytes() == files[path], f"{path.name} not replaced"


class Payload:
    """Unpickling this runs ``touch MARKER`` (the textbook hole a pickle cache has)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


# ---------------------------------------------------------------------------- hostile entries
def hostile_trees(marker: Path) -> dict[str, object]:
    """Expression trees that try to run code, name what is not a sympy class, or are too big."""
    cmd = f"touch {marker}"
    x = ["Symbol", "x", {"real": True}]
    deep: object = ["Integer", 1]
    for _ in range(F.MAX_DEPTH + 50):
        deep = ["exp", deep]
    return {
        "srepr text with __import__": f"__import__('os').system('{cmd}')",
        "srepr text of a sympy call": "Add(Integer(1), Symbol('x'))",
        "a call of __import__": ["__import__", "os"],
        "a call of os.system": ["os.system", cmd],
        "a call of eval": ["eval", f"__import__('os').system('{cmd}')"],
        "attribute access": ["Symbol.__class__.__subclasses__"],
        "a dunder name": ["__class__"],
        "a lambda": ["lambda", "x", ["Symbol", "x", {}]],
        "getattr": ["getattr", ["Symbol", "x", {}], "__reduce__"],
        "a non-whitelisted sympy class": ["Function", "f"],
        "a sympy function not stored": ["factorial", ["Integer", 100000]],
        "sympify of a string": ["sympify", f"__import__('os').system('{cmd}')"],
        "an assumption that is no assumption": ["Symbol", "x", {"__class__": True}],
        "an assumption of code": ["Symbol", "x", {"real": f"__import__('os').system('{cmd}')"}],
        "a Float of code": ["Float", f"__import__('os').system('{cmd}')", 53],
        "a huge Integer": ["Integer", int("9" * 2000)],
        "a huge Float precision": ["Float", "1.5", 10 ** 9],
        "a deep tree": deep,
        "a condition holding a Piecewise (sympy would fold it)": [
            "Piecewise", ["ExprCondPair", ["Integer", 1], ["StrictLessThan", [
                "Piecewise", ["ExprCondPair", x, ["StrictLessThan", x, ["Integer", 1]]], ["ExprCondPair", x, "true"]],
                ["Integer", 1]]], ["ExprCondPair", ["Integer", 0], "true"]],
    }


def hostile_entries(files: dict[Path, bytes], tree) -> dict[Path, bytes]:
    """Every entry with each expression replaced by ``tree`` (a valid checksum); an entry holding
    no expression gets ``tree`` as its whole payload (a wrong shape for every such step)."""
    out = {}
    for path, data in files.items():
        payload = json.loads(data)["payload"]
        bad = replace_exprs(payload, tree)
        out[path] = entry(kind_of(path), bad if bad != payload else {"expr": tree, "hostile": True})
    return out


#: each of these at every entry in turn; the other trees share one run (below)
AT_EVERY_ENTRY = ("srepr text with __import__", "a call of eval", "attribute access", "a lambda",
                  "a non-whitelisted sympy class", "a huge Integer")


@pytest.mark.parametrize("what", AT_EVERY_ENTRY)
def test_a_hostile_expression_at_every_entry_runs_nothing_and_is_recomputed(what, cache, caplog, tmp_path):
    marker = tmp_path / "pwned"
    tree = hostile_trees(marker)[what]
    rerun_and_check(cache, caplog, hostile_entries(cache[1], tree))
    assert not marker.exists()


def test_every_other_hostile_expression_runs_nothing_and_is_recomputed(cache, caplog, tmp_path):
    """The remaining trees dealt round the entries, so each entry holds one and each tree is tried."""
    marker = tmp_path / "pwned"
    trees = [t for name, t in hostile_trees(marker).items() if name not in AT_EVERY_ENTRY]
    damaged = {}
    for i, path in enumerate(cache[1]):
        damaged.update(hostile_entries({path: cache[1][path]}, trees[i % len(trees)]))
    assert len(cache[1]) >= len(trees)
    rerun_and_check(cache, caplog, damaged)
    assert not marker.exists()


def test_a_pickle_payload_at_every_entry_and_every_old_pickle_name_runs_nothing(cache, caplog, tmp_path):
    marker = tmp_path / "pwned"
    payload = pickle.dumps(Payload(marker))
    for path in cache[1]:
        path.with_suffix(".pickle").write_bytes(payload)   # the name the pickle cache used: never read
    rerun_and_check(cache, caplog, {path: payload for path in cache[1]})
    assert not marker.exists()
    assert "never read" not in caplog.text and ".pickle" not in caplog.text


def test_the_command_line_with_a_pickle_payload_at_every_entry(tmp_path):
    """The experiment as a user meets it: ``nsim feff`` over a cache whose every entry is a pickle
    payload prints its result, one line per entry on stderr, no traceback, and runs nothing."""
    cmd = [sys.executable, "-m", "nsim_theory", "feff", "exp(50*x) - 1", "--sigma", "1"]
    env = dict(os.environ, NSIM_CACHE_DIR=str(tmp_path / "cache"))
    clean = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert clean.returncode == 0 and clean.stderr == "", clean.stderr
    marker = tmp_path / "pwned"
    entries = sorted((tmp_path / "cache").rglob("*.json"))
    assert entries
    for path in entries:
        path.write_bytes(pickle.dumps(Payload(marker)))
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and again.stdout == clean.stdout
    assert not marker.exists() and "Traceback" not in again.stderr
    lines = again.stderr.splitlines()
    assert sorted(line.split(": ", 1)[0].removeprefix("symbolic cache entry ") for line in lines) == \
        [str(p) for p in entries]


def test_a_power_that_would_be_huge_stays_a_tree():
    """Compound nodes are built unevaluated: reading 2**(10**999) computes no number."""
    got = F.ExprReader().read(["Pow", ["Integer", 2], ["Pow", ["Integer", 10], ["Integer", 999]]])
    assert isinstance(got, sp.Pow) and got.base == 2 and isinstance(got.exp, sp.Pow) and got.exp.exp == 999


def test_the_reader_stops_at_its_node_budget_and_its_depth():
    reader = F.ExprReader()
    with pytest.raises(F.FormatError, match="more than 200000 sympy nodes"):
        reader.read(["Add", *[["Integer", i] for i in range(F.MAX_NODES + 5)]])
    deep: object = "pi"
    for _ in range(F.MAX_DEPTH + 1):
        deep = ["exp", deep]
    with pytest.raises(F.FormatError, match="nested deeper than"):
        F.ExprReader().read(deep)


# ---------------------------------------------------------------------------- damaged entries
def wrong_shape(path: Path, payload):
    """A payload of the entry's kind with a valid checksum but not of its step's shape."""
    kind = kind_of(path)
    if kind == "form-choice":
        return 1_000_000                                 # not an index of the step's forms
    if kind == "edge-stable":
        return {"tuple": [payload]}
    if kind in ("sup", "antiderivative"):
        return {"record": "Bounded", "fields": {"value": payload["fields"]["value"]}}     # a field missing
    if kind == "taylor" and payload["tuple"][0] is not None:
        return {"tuple": [{"list": payload["tuple"][0]["list"][:-1]}, payload["tuple"][1]]}   # a coefficient short
    return {"tuple": payload["tuple"][::-1]}           # the items in the wrong order


DAMAGES = {
    "truncated": lambda path, data: data[: len(data) // 2],
    "empty": lambda path, data: b"",
    "another schema": lambda path, data: entry(kind_of(path), json.loads(data)["payload"], schema=2),
    "another format": lambda path, data: entry(kind_of(path), json.loads(data)["payload"], fmt="other cache"),
    "another kind": lambda path, data: entry("closed" if kind_of(path) != "closed" else "sup",
                                             json.loads(data)["payload"]),
    "a field missing": lambda path, data: json.dumps(
        {k: v for k, v in json.loads(data).items() if k != "sha256"}).encode(),
    "a changed payload": lambda path, data: data.replace(b'"payload":', b'"payload":{"list":[],"was":', 1)[:-1]
                                            + b"}}",
    "a wrong checksum": lambda path, data: entry(kind_of(path), json.loads(data)["payload"], checksum="0" * 64),
    "a wrong shape": lambda path, data: entry(kind_of(path), wrong_shape(path, json.loads(data)["payload"])),
    "an int where the value is": lambda path, data: entry(kind_of(path), 1_000_000),
    "not UTF-8": lambda path, data: b"\xff\xfe\x00" + data,
    "too large": lambda path, data: data + b" " * (shape_cache.MAX_ENTRY_BYTES + 1),
    "nested too deep for JSON": lambda path, data: b'{"payload": ' + b"[" * 100_000,
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_entry_of_each_kind_is_recomputed_with_one_warning(damage, cache, caplog):
    files = cache[1]
    one_of_each = {}
    for path in files:
        one_of_each.setdefault(kind_of(path), path)
    assert set(one_of_each) == KINDS
    rerun_and_check(cache, caplog, {p: DAMAGES[damage](p, files[p]) for p in one_of_each.values()})


def test_a_warning_says_what_was_wrong(cache, caplog):
    path = next(p for p in cache[1] if kind_of(p) == "rewrites")
    rerun_and_check(cache, caplog, {path: entry("rewrites", {"tuple": [{"list": [{"expr": ["eval", "1"]}]},
                                                                       {"list": []}]})})
    (message,) = [r.getMessage() for r in caplog.records]
    assert message == (f"symbolic cache entry {path}: not a rewrites value (tuple of (list of at least 1 expr, "
                       "list of str)): 'eval' is not a whitelisted sympy class; computed again")


# ---------------------------------------------------------------------------- exact round trip
@pytest.fixture(scope="module")
def stored_values(tmp_path_factory):
    """Every (step, shape, value) the library hands the disk cache over the catalog and the
    families' draws, recorded on the way in."""
    from nsim_theory.bench.laws import FAMILY_DRAWS
    from nsim_theory.catalog import CATALOG
    from nsim_theory.strategies import law_from_family
    seen = []
    real = shape_cache.cached_step

    def recording(step, args, compute, shape):
        value = real(step, args, compute, shape)
        seen.append((step, shape, value, shape_cache.entry_path(step, args)))
        return value
    mp = pytest.MonkeyPatch()
    for module in (shape_cache, kernels, series, closed, edge, calibration):
        mp.setattr(module, "cached_step", recording)
    rng = np.random.default_rng(5)
    try:
        with shape_cache.using(tmp_path_factory.mktemp("roundtrip")):
            clear_shape_caches()
            for name in CATALOG:
                law = Law(name)
                N.evaluate(law, SIGMA, errors="flag")
                law.energy
            for family, draw in FAMILY_DRAWS.items():
                N.evaluate(law_from_family(family, **draw(rng)), SIGMA, errors="flag")
            clear_shape_caches()
    finally:
        mp.undo()
    return seen


def test_every_value_the_library_stores_reads_back_exactly(stored_values, caplog):
    assert {step for step, *_ in stored_values} == KINDS
    for step, shape, value, path in stored_values:
        text = shape_cache.entry_text(step, shape, value)       # raises if it would not be stored
        back = shape.decode(json.loads(text)["payload"], F.ExprReader())
        assert back == value and repr(back) == repr(value)
        for a, b in zip(_exprs(back), _exprs(value)):
            assert sp.srepr(a) == sp.srepr(b)                # assumptions, Float precision, Dummy indices
        got, problem = shape_cache.read_entry(path, step, shape)
        assert problem in (None, "") and (problem == "" or got == value)
    assert not [r for r in caplog.records if r.name == "nsim_theory.cache"]


def _exprs(value):
    if isinstance(value, sp.Basic):
        yield value
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _exprs(v)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _exprs(v)
    elif isinstance(value, forms.Bounded):
        yield from _exprs(value.value)


_NAMES = st.sampled_from(["x", "mu", "k0", "t", "y_1"])
_ASSUMED = st.dictionaries(st.sampled_from(["real", "positive", "negative", "integer", "nonzero", "finite"]),
                           st.booleans(), max_size=2)


@st.composite
def _atoms(draw):
    kind = draw(st.sampled_from(["symbol", "dummy", "integer", "rational", "float", "constant"]))
    if kind in ("symbol", "dummy"):
        assumed = draw(_ASSUMED)
        try:
            return (sp.Symbol if kind == "symbol" else sp.Dummy)(draw(_NAMES), **assumed)
        except Exception:  # contradictory assumptions
            return sp.Symbol(draw(_NAMES))
    if kind == "integer":
        return sp.Integer(draw(st.integers(-10 ** 30, 10 ** 30)))
    if kind == "rational":
        return sp.Rational(draw(st.integers(-99, 99)), draw(st.integers(1, 99)))
    if kind == "float":
        return sp.Float(draw(st.floats(allow_nan=False, allow_infinity=False)), precision=draw(st.integers(2, 300)))
    return draw(st.sampled_from([c for c in F.CONSTANTS.values() if isinstance(c, sp.Expr)]))


def _built(make):
    """``make(*args)``, or the first argument where sympy refuses these arguments."""
    def build(args):
        try:
            return make(*args)
        except (TypeError, ValueError):
            return args[0] if isinstance(args[0], sp.Expr) else args[1]
    return build


_FUNCS = [sp.exp, sp.log, sp.Abs, sp.sign, sp.sinh, sp.atan, sp.Heaviside, F.CLASSES["expm1"], F.CLASSES["log1p"]]
_expressions = st.recursive(
    _atoms(),
    lambda inner: st.one_of(
        st.tuples(inner, inner).map(_built(lambda a, b: sp.Add(a, b, evaluate=False))),
        st.tuples(inner, inner).map(_built(lambda a, b: sp.Mul(a, b, evaluate=False))),
        st.tuples(inner, inner).map(_built(lambda a, b: sp.Pow(a, b, evaluate=False))),
        st.tuples(st.sampled_from(_FUNCS), inner).map(_built(lambda f, a: f(a, evaluate=False))),
        # conditions of atoms: sympy folds a Piecewise inside a condition, evaluating what it holds
        st.tuples(inner, _atoms(), _atoms()).map(_built(
            lambda a, b, c: sp.Piecewise((a, sp.StrictLessThan(b, c, evaluate=False)), (b, True), evaluate=False)))),
    max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(_expressions)
def test_any_whitelisted_tree_reads_back_exactly(expr):
    """Symbols' assumptions, Dummy indices, Float precision and argument order survive; a Dummy
    of one index read in one entry is one object."""
    try:
        tree = F.expr_tree(expr)
    except F.FormatError:       # a class outside the whitelist, which the cache does not store
        return
    reader = F.ExprReader()
    back = reader.read(json.loads(json.dumps(tree)))
    assert back == expr and F.expr_tree(back) == tree       # srepr itself cannot print some such trees
    dummies: dict[int, object] = {}
    for atom in reader.atoms.values():
        if isinstance(atom, sp.Dummy):
            assert dummies.setdefault(atom.dummy_index, atom) is atom


# ---------------------------------------------------------------------------- shapes
_PAIR = F.tuple_of(F.EXPR, F.EXPR)
SHAPES_AND_VALUES = [
    (F.FLOAT, 0.1), (F.FLOAT, float("inf")), (F.INT, -7), (F.BOOL, False), (F.STR, "note"),
    (F.optional(F.EXPR), None), (F.int_in(-1, 2), -1), (F.list_of(F.STR, min_len=1, max_len=2), ["a"]),
    (F.dict_of(_PAIR, ("feff", "x_eff")), {"feff": (sp.pi, sp.S.Half), "x_eff": (sp.oo, sp.Symbol("y"))}),
    (F.record(forms.Bounded, value=F.optional(F.EXPR), note=F.STR), forms.Bounded(sp.Float("0.1", 80), "")),
]


@pytest.mark.parametrize("shape, value", SHAPES_AND_VALUES, ids=[repr(s) for s, _ in SHAPES_AND_VALUES])
def test_each_shape_reads_back_what_it_wrote_and_refuses_its_neighbours(shape, value):
    node = json.loads(json.dumps(shape.encode(value)))
    back = shape.decode(node, F.ExprReader())
    assert back == value and type(back) is type(value)
    for other in (True, 1, 1.5, "s", None, [node], {"tuple": [node]}, {"list": node}):
        if type(other) is type(node) in (int, bool, str) or (other is None and "or None" in shape.what):
            continue        # a neighbour of the same kind as the value (another int, say) fits
        with pytest.raises(F.FormatError):
            shape.decode(other, F.ExprReader())


@pytest.mark.parametrize("shape, value", [
    (F.INT, True), (F.BOOL, 1), (F.int_in(-1, 2), 3), (F.list_of(F.STR, max_len=1), ["a", "b"]),
    (F.tuple_of(F.STR), ("a", "b")), (F.dict_of(F.STR, ("a",)), {"b": "x"}), (F.EXPR, 1),
    (F.EXPR, sp.Function("f")(sp.Symbol("x"))), (F.EXPR, sp.Integral(sp.Symbol("x"), sp.Symbol("x")))])
def test_a_value_outside_its_shape_or_the_whitelist_is_not_written(shape, value):
    with pytest.raises(F.FormatError):
        shape_cache.entry_text("step", shape, value)
