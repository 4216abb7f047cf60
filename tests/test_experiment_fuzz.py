"""Property-based tests of the experiment loader: bad files fail with the project's own error.

Malformed and random experiment files — random TOML text, the paper's file with its lines
mangled, and documents derived from the paper's experiment with keys deleted, renamed or added
and values replaced by random values of any TOML type — are fed to :func:`load_experiment` and
:func:`parse_experiment`. Every failure must be a :class:`FlexlinkError` whose message is one
non-empty line; any other exception (a traceback for the user) fails the test.

``FLEXLINK_FUZZ_SCALE=50 pytest tests/test_experiment_fuzz.py`` runs 50 times more examples.
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from flexlink.errors import FlexlinkError
from flexlink.experiments import ExperimentConfig, load_experiment, paper_experiment_path
from flexlink.experiments.config import parse_experiment

PAPER_TEXT = paper_experiment_path().read_text(encoding="utf-8")
PAPER: dict[str, Any] = tomllib.loads(PAPER_TEXT)
_SCALE = float(os.environ.get("FLEXLINK_FUZZ_SCALE", "1"))  # e.g. 50 for a deep search
FAST = settings(
    max_examples=int(60 * _SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
LOADS = settings(
    max_examples=int(15 * _SCALE), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


# ---------------------------------------------------------------------------------- helpers
def _event(label: str) -> None:
    """Record an outcome for ``--hypothesis-show-statistics`` (only inside a hypothesis test)."""
    if currently_in_test_context():
        event(label)


def check(fn: Any, *args: Any) -> FlexlinkError | None:
    """Call ``fn``; a failure must be a FlexlinkError with a one-line, non-empty message."""
    try:
        fn(*args)
    except FlexlinkError as exc:
        _event(f"{fn.__name__}: {type(exc).__name__}")
        message = str(exc)
        assert message.strip(), f"empty message from {type(exc).__name__}"
        assert len(message.splitlines()) == 1, f"multi-line message: {message!r}"
        return exc
    _event(f"{fn.__name__}: accepted")
    return None


def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ch == "\x7f":
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (dt.datetime, dt.date, dt.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = (f"{_toml_string(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{" + ", ".join(items) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def dump_toml(document: dict[str, Any]) -> str:
    """A TOML document for ``document`` (nested tables written inline)."""
    return "".join(f"{_toml_string(k)} = {_toml_value(v)}\n" for k, v in document.items())


def leaf_paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key/index path into ``node`` (tables, their keys and list entries)."""
    paths = []
    if isinstance(node, dict):
        for key, value in node.items():
            paths.append((*prefix, key))
            paths.extend(leaf_paths(value, (*prefix, key)))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            paths.append((*prefix, i))
            paths.extend(leaf_paths(value, (*prefix, i)))
    return paths


def parent_of(document: Any, path: tuple) -> Any:
    node = document
    for part in path[:-1]:
        node = node[part]
    return node


# ---------------------------------------------------------------------------------- strategies
_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.integers(min_value=-3, max_value=40),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e-300, 1e300, 0.5, 2.0]),
    _text,
    st.sampled_from(["circle", "line", "polyline", "five-bar", "paper-5r", "daqp", "riccati"]),
    st.datetimes(min_value=dt.datetime(1, 1, 1, 0, 0)),
    st.dates(),
    st.times(),
)
_values = st.recursive(
    _scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(_text, children, max_size=3)
    ),
    max_leaves=8,
)
_ops = st.sampled_from(["delete", "rename", "replace", "add"])


@st.composite
def mutated_documents(draw: st.DrawFn, max_ops: int = 4) -> dict[str, Any]:
    """The paper's document with 1..max_ops random deletions, renames, replacements, additions."""
    document = copy.deepcopy(PAPER)
    for _ in range(draw(st.integers(1, max_ops))):
        paths = leaf_paths(document)
        op = draw(_ops)
        if not paths:
            op = "add"
        if op == "add":
            tables = [()] + [p for p in paths if isinstance(parent_of(document, (*p, 0)), dict)]
            table = parent_of(document, (*draw(st.sampled_from(tables)), None))
            table[draw(_text)] = draw(_values)
            continue
        path = draw(st.sampled_from(paths))
        parent = parent_of(document, path)
        key = path[-1]
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(_values)
        elif isinstance(parent, dict):  # rename
            parent[draw(_text.filter(lambda k, p=parent: k not in p))] = parent.pop(key)
    return document


_numeric_paths = [
    p for p in leaf_paths(PAPER) if isinstance(parent_of(PAPER, p)[p[-1]], (int, float))
]


@st.composite
def perturbed_documents(draw: st.DrawFn) -> dict[str, Any]:
    """The paper's document with a few numbers changed: most of these pass validation."""
    document = copy.deepcopy(PAPER)
    for path in draw(st.lists(st.sampled_from(_numeric_paths), min_size=1, max_size=3)):
        parent = parent_of(document, path)
        old = parent[path[-1]]
        if isinstance(old, bool):
            continue
        if isinstance(old, int):
            # a path drawn twice may already hold a negative number: keep the interval valid
            high = max(-2, 3 * old + 3)
            parent[path[-1]] = draw(st.one_of(st.integers(-2, high), st.just(0)))
        else:
            factor = draw(st.sampled_from([0.0, -1.0, 1e-6, 0.1, 0.9, 1.1, 10.0, 1e6]))
            parent[path[-1]] = draw(
                st.one_of(st.just(old * factor), st.sampled_from([math.nan, math.inf, -math.inf]))
            )
    return document


@st.composite
def mangled_text(draw: st.DrawFn) -> str:
    """The paper's file with lines dropped, duplicated, swapped or with characters changed."""
    lines = PAPER_TEXT.splitlines()
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["drop", "dup", "swap", "char", "cut"]))
        if op == "drop":
            del lines[i]
        elif op == "dup":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif lines[i]:
            k = draw(st.integers(0, len(lines[i]) - 1))
            new = draw(st.characters(blacklist_categories=("Cs",)))
            lines[i] = lines[i][:k] + (new if op == "char" else "") + lines[i][k + 1 :]
        if not lines:
            break
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory for the generated files (one per module, reused by every example)."""
    return tmp_path_factory.mktemp("fuzz")


# ---------------------------------------------------------------------------------- tests
def test_the_serialiser_round_trips_the_paper_document(workdir: Path) -> None:
    text = dump_toml(PAPER)
    assert tomllib.loads(text) == PAPER
    path = workdir / "paper_inline.toml"
    path.write_text(text, encoding="utf-8")
    assert isinstance(load_experiment(path), ExperimentConfig)


@FAST
@given(document=mutated_documents())
def test_mutated_documents_fail_cleanly(document: dict[str, Any]) -> None:
    check(parse_experiment, document, "fuzz.toml")


@FAST
@given(document=st.dictionaries(_text, _values, max_size=6))
def test_random_documents_fail_cleanly(document: dict[str, Any]) -> None:
    error = check(parse_experiment, document, "fuzz.toml")
    if "name" not in document:
        assert error is not None and "name" in str(error)


@FAST
@given(text=st.one_of(st.text(max_size=200), mangled_text()))
def test_random_and_mangled_toml_text_fails_cleanly(text: str, workdir: Path) -> None:
    path = workdir / "text.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        assert check(load_experiment, path) is not None
        return
    if check(parse_experiment, document, str(path)) is None and text.count("\n") < 20:
        check(load_experiment, path)  # a valid short document: plan it too


@LOADS
@given(document=st.one_of(perturbed_documents(), mutated_documents(max_ops=2)))
def test_full_loads_of_derived_files_fail_cleanly(document: dict[str, Any], workdir: Path) -> None:
    path = workdir / "derived.toml"
    path.write_text(dump_toml(document), encoding="utf-8")
    check(load_experiment, path)


def test_undecodable_and_unreadable_files_fail_cleanly(workdir: Path) -> None:
    binary = workdir / "binary.toml"
    binary.write_bytes(b"name = \xff\xfe\n")
    assert "not valid TOML" in str(check(load_experiment, binary))
    assert "does not exist" in str(check(load_experiment, workdir / "missing.toml"))
    assert "does not exist" in str(check(load_experiment, workdir))


@pytest.mark.parametrize(
    ("document", "fragment"),
    [
        ({"name": "x", "a\nb": 1}, "'a\\nb': unknown key"),
        ({"name": "x", "a.b": 1}, "'a.b': unknown key"),
        ({"name": "x", "seed": -1}, "seed"),
        ({"name": "x", "trajectory": {"n_via": 10**6}}, "trajectory.n_via"),
    ],
)
def test_regressions_found_by_the_fuzzer(document: dict[str, Any], fragment: str) -> None:
    """Keys with line breaks gave multi-line messages; a negative seed crashed numpy at run
    time; a huge ``n_via`` made loading take minutes."""
    error = check(parse_experiment, document, "f.toml")
    assert error is not None and fragment in str(error)
