"""Every link between the README and docs/ leads somewhere: the file exists, and a #section names
a heading of that file (GitHub's anchors); every file of the repository the docs name in code
(`c5xd/printer/connection.py`, `slicing/rays.py`) exists. The reference moved out of the README
into docs/ while the daemon's files moved into folders: a renamed page, heading or module would
otherwise leave readers at a dead link or looking for a file that is not there."""
from __future__ import annotations

import re

from .conftest import REPO

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
TOP = "c5xd|slicing|kinematics|clients|benchmarks|tests|scripts|config|systemd|examples|docs"
MADE_BY_TESTS = {"tests/artifacts/"}
# written by the integrator with the house's new parts (issue 23): linked before it exists
NOT_YET: set[str] = set()


def anchors(text: str) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"^(```|~~~).*?^\1", "", text, flags=re.M | re.S)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-")
            for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def test_every_relative_link_and_anchor_resolves():
    broken, count = [], 0
    for doc in DOCS:
        for number, line in enumerate(doc.read_text().splitlines(), 1):
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"[a-z]+:", target):
                    continue   # http:, file:, mailto: are not this repository's
                count += 1
                path, _, anchor = target.partition("#")
                file = (doc.parent / path).resolve() if path else doc
                name = file.relative_to(REPO).as_posix() if file.is_relative_to(REPO) else str(file)
                if not file.exists():
                    if name not in NOT_YET:
                        broken.append(f"{doc.relative_to(REPO)}:{number}: {target}: no such file")
                elif anchor and anchor not in anchors(file.read_text()):
                    broken.append(f"{doc.relative_to(REPO)}:{number}: {target}: no heading #{anchor} in {name}")
    assert not broken, "\n".join(broken)
    assert count >= 30, count


def test_every_file_the_docs_name_exists():
    missing, count = [], 0
    for doc in DOCS:
        for number, line in enumerate(doc.read_text().splitlines(), 1):
            for path in re.findall(rf"`((?:{TOP})/[\w./-]*)`", line):
                count += 1
                # c5xd/jobs/slicer.validate_inputs names a function of c5xd/jobs/slicer.py
                module = re.sub(r"\.\w+$", ".py", path)
                if path not in MADE_BY_TESTS and not (REPO / path).exists() and not (REPO / module).is_file():
                    missing.append(f"{doc.relative_to(REPO)}:{number}: {path}")
    assert not missing, "files the docs name that do not exist:\n" + "\n".join(missing)
    assert count >= 50, count


def test_the_machines_page_lists_every_bundled_machine():
    from c5xd.machine.bundled import bundled
    rows = re.findall(r"^\| `([\w.-]+)`", (REPO / "docs" / "machines.md").read_text(), re.M)
    assert sorted(rows) == sorted(b.name for b in bundled()), "docs/machines.md's table of bundled machines"
