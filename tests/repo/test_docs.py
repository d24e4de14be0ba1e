"""The documentation that ships: generated lists current, links inside the repository, no page
pointing outside it, and a README short enough to be read.

The lists in docs/ (configuration keys, frames, faults, plant knobs) are generated from their
sources by ``docs/generate.py``; a page whose list no longer matches its source is stale, and this
fails naming it.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", ROOT / "SECURITY.md", *sorted((ROOT / "docs").glob("*.md"))]
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
_HEADING = re.compile(r"^#{1,6} (.+)$", re.MULTILINE)


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def test_generated_lists_match_their_sources() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "generate.py"), "--check"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr + proc.stdout


def test_every_generated_block_is_filled() -> None:
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in re.finditer(r"<!-- generated: ([a-z0-9-]+) [^>]*-->\n<!-- end generated", text):
            pytest.fail(f"{page.name}: generated block {m.group(1)} is empty")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_links_stay_in_the_repository_and_resolve(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    for target in _LINK.findall(text):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        path_part, _, anchor = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        assert dest.is_relative_to(ROOT), f"{page.name} links outside the repository: {target}"
        assert dest.exists(), f"{page.name} links to a missing file: {target}"
        if anchor and dest.suffix == ".md":
            anchors = {_slug(h) for h in _HEADING.findall(dest.read_text(encoding="utf-8"))}
            assert anchor in anchors, f"{page.name}: no heading #{anchor} in {dest.name}"


def test_nothing_in_the_repository_points_outside_it() -> None:
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    here = Path(__file__).name
    bad = []
    for name in files:
        path = ROOT / name
        if name.endswith(here) or not path.is_file() or path.stat().st_size > 2_000_000:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        if "../shared" in text or "shared/docs" in text or "shared/seed" in text:
            bad.append(name)
    assert not bad, f"these files point at a folder users do not have: {bad}"


def test_readme_stays_an_entry_page() -> None:
    lines = (ROOT / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines <= 220, f"README.md has {lines} lines: reference belongs under docs/"


_TEST_REF = re.compile(r"`(tests/[\w/]+\.py)(?:::(test_\w+))?")
_BARE_TEST = re.compile(r"`(test_\w+)`")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_test_a_page_names_exists(page: Path) -> None:
    """A claim backed by a named test is only as good as the name: it must exist."""
    text = page.read_text(encoding="utf-8")
    defined = {m for f in (ROOT / "tests").rglob("test_*.py")
               for m in re.findall(r"^def (test_\w+)", f.read_text(encoding="utf-8"), re.M)}
    for path, name in _TEST_REF.findall(text):
        file = ROOT / path
        assert file.exists(), f"{page.name} names {path}, which does not exist"
        if name:
            assert re.search(rf"^def {name}\b", file.read_text(encoding="utf-8"), re.M), \
                f"{page.name} names {path}::{name}, which does not exist"
    for name in _BARE_TEST.findall(text):
        assert name in defined, f"{page.name} names {name}, which no test file defines"
