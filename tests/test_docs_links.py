# SPDX-License-Identifier: MIT
"""The repository explains itself: no citation of notes that are not in it, no internal issue numbers, and every
``docs/<page>.md#anchor`` that code or docs point at exists (GitHub's heading slugs)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTES = re.compile(r"\b(REFERENCE|STUDENT|MISSION|DREAMER|NEWTON|DESIGN|STYLE)\.md\b")
ISSUE = re.compile(r"\(issue \d+|\bissue \d+ (section|§)|\bissues? \d+\)")
DOC_REF = re.compile(r"(?<![\w/.-])((?:docs/)?[\w./-]*\.md)#([\w-]+)")


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "*.py", "*.md", "*.sh", "*.toml"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [ROOT / p for p in out.splitlines() if (ROOT / p).is_file() and p != "tests/test_docs_links.py"]


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped (but - and _), spaces to -."""
    s = re.sub(r"[`*]", "", heading.strip().lower())
    s = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", s)
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in page.read_text().splitlines():
        m = re.match(r"#{1,6}\s+(.*)", line)
        if not m:
            continue
        base = _slug(m.group(1))
        k = seen.get(base, 0)
        out.add(base if k == 0 else f"{base}-{k}")
        seen[base] = k + 1
    return out


def test_no_citation_of_notes_outside_the_repository():
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in _tracked() for i, line in enumerate(p.read_text().splitlines(), 1)
            if NOTES.search(line)]
    assert hits == [], "cite docs/ pages of this repository instead: " + ", ".join(hits[:10])


def test_no_internal_issue_numbers():
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in _tracked() for i, line in enumerate(p.read_text().splitlines(), 1)
            if ISSUE.search(line)]
    assert hits == [], "name the feature, not the tracker's number: " + ", ".join(hits[:10])


def test_every_docs_anchor_exists():
    broken = []
    cache: dict[Path, set[str]] = {}
    for p in _tracked():
        for i, line in enumerate(p.read_text().splitlines(), 1):
            for ref, anchor in DOC_REF.findall(line):
                page = (p.parent / ref) if ref.startswith((".", "..")) or (p.parent / ref).is_file() else ROOT / ref
                if not page.is_file():
                    page = ROOT / "docs" / Path(ref).name if (ROOT / "docs" / Path(ref).name).is_file() else page
                if not page.is_file():
                    broken.append(f"{p.relative_to(ROOT)}:{i}: {ref} (no such page)")
                    continue
                if anchor not in cache.setdefault(page, _anchors(page)):
                    broken.append(f"{p.relative_to(ROOT)}:{i}: {ref}#{anchor}")
    assert broken == [], f"{len(broken)} dead links: " + "; ".join(broken[:15])
