"""docs/equations.md stays true: every equation has a row, every name in it exists.

The file maps each of the paper's equations 1-45 to the code that implements it and the
tests that check it. These tests parse its tables and fail when a row is missing or
doubled, when a named object does not import, when a named test is not defined in its
file, when a named file is gone, or when none of a row's laws cites its equation any
more. They import the named modules but never run the named tests.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "equations.md"
N_EQUATIONS = 45
ANALYSIS_ONLY = "analysis only"

_SPAN = re.compile(r"`([^`]+)`")
_NAME = re.compile(r"^(?:control|server|web)(?:\.[A-Za-z_]\w*)+$")
_TEST = re.compile(r"^(tests/[\w/]+\.py)::(\w+)(?:::(\w+))?$")
_PATH = re.compile(r"^[\w.-]+(?:/[\w.-]+)*(?:\.(?:md|py|toml|json)|/)$")
_EQ_CELL = re.compile(r"^\((\d+)\)$")
# A citation: "eq." or "eqs." then numbers joined by "-", ",", "and"; parentheses optional.
_CITE = re.compile(r"\beqs?\.\s*((?:\(?\d+\)?(?:'s)?(?:\s*(?:-|,|and)\s*)?)+)", re.IGNORECASE)

# Rows whose laws do not cite the equation in a docstring, and why that is acceptable.
CITATION_EXEMPT: dict[int, str] = {
    1: "the plant's dynamics, not a law: the mechanics docstrings derive them instead",
    31: "Appendix B only lists the angles; kinematics.py cites the axes and points",
}


@dataclass(frozen=True)
class Row:
    """One table row: first cell, code cell and tests cell, and the line it is on."""

    key: str
    code: str
    tests: str
    line: int


def split_cells(line: str) -> list[str]:
    """Cells of a Markdown table line; an escaped ``\\|`` stays in its cell (as on GitHub)."""
    inner = line.strip().removeprefix("|").removesuffix("|")
    return [c.replace("\\|", "|").strip() for c in re.split(r"(?<!\\)\|", inner)]


@cache
def doc_text() -> str:
    return DOC.read_text(encoding="utf-8")


@cache
def table_rows() -> tuple[Row, ...]:
    """Rows of every five-column table (equation rows and the unnumbered ones)."""
    rows = []
    for i, line in enumerate(doc_text().splitlines(), start=1):
        if not line.startswith("|") or set(line) <= set("|- "):
            continue
        cells = split_cells(line)
        if len(cells) != 5 or cells[0] in ("Eq.", "Where"):
            continue
        rows.append(Row(cells[0], cells[2], cells[3], i))
    return tuple(rows)


def equation_rows() -> list[tuple[int, Row]]:
    out = []
    for row in table_rows():
        m = _EQ_CELL.match(row.key)
        if m:
            out.append((int(m.group(1)), row))
    return out


def spans(text: str) -> list[str]:
    return _SPAN.findall(text)


def all_spans() -> list[str]:
    return spans(doc_text())


def resolve(dotted: str) -> object:
    """Import the longest importable prefix of ``dotted``, then walk the attributes."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:n]))
        except ModuleNotFoundError as exc:
            if exc.name is None or not ".".join(parts[:n]).startswith(exc.name):
                raise  # the module exists but one of its own imports is missing
            continue
        for attr in parts[n:]:
            obj = getattr(obj, attr)  # AttributeError names what is missing
        return obj
    raise ModuleNotFoundError(dotted)


def cited_equations(text: str | None) -> set[int]:
    """Equation numbers a docstring cites: "Eq. (13)", "eqs. 20-25", "Eqs. (14), (16)"."""
    found: set[int] = set()
    for m in _CITE.finditer(text or ""):
        nums = [int(x) for x in re.findall(r"\d+", m.group(1))]
        found.update(nums)
        for a, b in re.findall(r"(\d+)\)?\s*-\s*\(?(\d+)", m.group(1)):
            found.update(range(int(a), int(b) + 1))
    return found


def docstrings_of(obj: object) -> str:
    """The object's docstring and that of the module defining it."""
    target = getattr(obj, "py_func", obj)  # numba dispatchers keep the Python function
    module = inspect.getmodule(target)
    own = inspect.getdoc(target) if callable(target) or inspect.isclass(target) else ""
    return "\n".join(filter(None, [own, module.__doc__ if module else ""]))


@cache
def defined_tests(path: str) -> frozenset[str]:
    """``name`` and ``Class::name`` of every test function defined in a file."""
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    names = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef):
                    names.add(f"{node.name}::{sub.name}")
    return frozenset(n for n in names if n.split("::")[-1].startswith("test"))


# ------------------------------------------------------------------------------ the parser


def test_cell_splitting_keeps_escaped_pipes() -> None:
    assert split_cells(r"| (21) | cost `J = \|\|A C - B\|\|^2` | `a.b` | `t` | n |") == [
        "(21)", "cost `J = ||A C - B||^2`", "`a.b`", "`t`", "n",
    ]  # fmt: skip
    assert split_cells("|a|b|") == ["a", "b"]


def test_citation_parser() -> None:
    assert cited_equations("Eq. (13) (sign-corrected): smoothed") == {13}
    assert cited_equations("Eqs. (2)-(5) with the RBF regressor of eqs. (27)-(29).") == {
        2, 3, 4, 5, 27, 28, 29,
    }  # fmt: skip
    assert cited_equations("Eqs. 20 and 24: spool voltages") == {20, 24}
    assert cited_equations("Eqs. (14), (16): f_dot") == {14, 16}
    assert cited_equations("Eq. (15)'s V_A") == {15}
    assert cited_equations("Appendix B: task pose") == set()
    assert cited_equations("frequency 20 Hz") == set()


def test_resolve_finds_modules_attributes_and_methods() -> None:
    from control.laws import position

    assert resolve("control.laws.position") is position
    assert resolve("control.laws.position.sliding_surface") is position.sliding_surface
    assert callable(resolve("control.params.gains.ControllerGains.f_0_n"))
    with pytest.raises(AttributeError):
        resolve("control.laws.position.no_such_law")
    with pytest.raises(AttributeError):
        resolve("control.no_such_module.f")
    with pytest.raises(ModuleNotFoundError):
        resolve("no_such_package.f")


# ------------------------------------------------------------------------------ the tables


def test_every_equation_has_exactly_one_row() -> None:
    numbers = [n for n, _ in equation_rows()]
    doubled = sorted({n for n in numbers if numbers.count(n) > 1})
    missing = sorted(set(range(1, N_EQUATIONS + 1)) - set(numbers))
    extra = sorted(set(numbers) - set(range(1, N_EQUATIONS + 1)))
    assert not doubled, f"equations with more than one row: {doubled}"
    assert not missing, f"equations without a row: {missing}"
    assert not extra, f"rows for equations the paper does not have: {extra}"


def test_code_and_test_cells_hold_only_names() -> None:
    """Every row names code (or says analysis only) and at least one test, all in backticks."""
    problems = []
    for row in table_rows():
        code_names = spans(row.code)
        rest = _SPAN.sub("", row.code).replace("<br>", "").strip()
        if code_names:
            if rest or not all(_NAME.match(s) for s in code_names):
                problems.append(f"line {row.line}: code cell {row.code!r}")
        elif rest != ANALYSIS_ONLY:
            problems.append(f"line {row.line}: code cell names nothing: {row.code!r}")
        test_ids = spans(row.tests)
        rest = _SPAN.sub("", row.tests).replace("<br>", "").strip()
        if not test_ids or rest or not all(_TEST.match(s) for s in test_ids):
            problems.append(f"line {row.line}: tests cell {row.tests!r}")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("name", sorted({s for s in all_spans() if _NAME.match(s)}))
def test_named_object_exists(name: str) -> None:
    resolve(name)


@pytest.mark.parametrize("node_id", sorted({s for s in all_spans() if _TEST.match(s)}))
def test_named_test_exists(node_id: str) -> None:
    path, cls, func = _TEST.match(node_id).groups()  # type: ignore[union-attr]
    assert (ROOT / path).is_file(), f"{path} does not exist"
    wanted = f"{cls}::{func}" if func else cls
    assert wanted in defined_tests(path), f"{wanted} is not a test defined in {path}"


@pytest.mark.parametrize("path", sorted({s for s in all_spans() if _PATH.match(s)}))
def test_named_path_exists(path: str) -> None:
    target = ROOT / path
    assert target.is_dir() if path.endswith("/") else target.is_file(), f"{path} is missing"


def test_each_rows_code_cites_its_equation() -> None:
    """A law named for eq. N says so in its docstring (or its module's), as the rules ask."""
    problems = []
    for n, row in equation_rows():
        names = spans(row.code)
        if not names or n in CITATION_EXEMPT:
            continue
        docs = []
        for s in names:
            try:
                docs.append(docstrings_of(resolve(s)))
            except (AttributeError, ImportError):
                continue  # reported by test_named_object_exists
        if not any(n in cited_equations(d) for d in docs):
            problems.append(f"eq. ({n}): none of {names} cites it")
    assert not problems, "\n".join(problems)


def test_citation_exemptions_are_still_needed() -> None:
    """An exemption goes once the code cites the equation after all."""
    rows = dict(equation_rows())
    for n in CITATION_EXEMPT:
        names = spans(rows[n].code)
        cited = [s for s in names if n in cited_equations(docstrings_of(resolve(s)))]
        assert not cited, f"eq. ({n}) is cited by {cited}: drop it from CITATION_EXEMPT"
