"""docs/dependencies.md names the license of every dependency, as its installed metadata says.

c5xd is GPL-3.0-or-later, so every runtime dependency must be under a license compatible with
it; the table is where a reader (or a packager) checks that. These tests keep it whole: every
dependency pyproject.toml lists, and everything the installed runtime ones pull in, has a row;
the test extra's rows say test-only; a row's license is what the installed package states."""
from __future__ import annotations

import importlib.metadata as md
import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[2]
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
DOC = REPO / "docs" / "dependencies.md"


def license_tables() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """(runtime rows, test-only rows), each package name -> its cells, from the Licenses section."""
    section = DOC.read_text().split("\n## Licenses\n", 1)[1].split("\n## ", 1)[0]
    tables = re.findall(r"((?:^\|.*\|\n)+)", section, re.M)
    assert len(tables) == 2, "the Licenses section has a runtime table and a test-only table"
    rows = []
    for table in tables:
        cells = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]
        rows.append({canonicalize_name(c[0]): c for c in cells})
    return rows[0], rows[1]


def _names(requirements: list[str]) -> set[str]:
    return {canonicalize_name(Requirement(r).name) for r in requirements}


def _runtime_closure() -> set[str]:
    """The runtime dependencies and, where they are installed, what they require in turn."""
    seen: set[str] = set()
    todo = list(PROJECT["dependencies"])
    while todo:
        req = Requirement(todo.pop())
        name = canonicalize_name(req.name)
        if name in seen or (req.marker and not req.marker.evaluate({"extra": ""})):
            continue
        seen.add(name)
        try:
            todo += md.distribution(req.name).requires or []
        except md.PackageNotFoundError:
            pass
    return seen


def test_every_runtime_dependency_has_its_license_in_the_docs():
    runtime, _ = license_tables()
    missing = sorted(_names(PROJECT["dependencies"]) - runtime.keys())
    assert not missing, f"{DOC.name}: no license row for the runtime dependencies {missing}"
    pulled_in = sorted(_runtime_closure() - runtime.keys())
    assert not pulled_in, f"{DOC.name}: no license row for {pulled_in}, which the runtime dependencies require"


def test_the_test_extra_is_marked_test_only():
    runtime, test_only = license_tables()
    extra = _names(PROJECT["optional-dependencies"]["test"])
    assert not sorted(extra - test_only.keys()), f"{DOC.name}: no test-only row for {sorted(extra - test_only.keys())}"
    assert all(cells[-1].startswith("test-only") for cells in test_only.values())
    # one package in both tables would leave a reader unsure whether c5xd runs on it
    assert not test_only.keys() & runtime.keys()


def test_each_license_is_the_one_the_installed_package_states():
    runtime, test_only = license_tables()
    checked = 0
    for name, cells in {**runtime, **test_only}.items():
        try:
            expression = md.metadata(name).get("License-Expression")
        except md.PackageNotFoundError:
            continue
        if expression:
            assert cells[2].split(" (")[0] == expression, f"{DOC.name}: {name} is {expression!r}, not {cells[2]!r}"
            checked += 1
    assert checked >= 10
