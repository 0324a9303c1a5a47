"""The repository stands on its own: no file outside ``tests/`` points at documents a
clone does not have, and every ``docs/*.md#anchor`` citation resolves to a heading."""

from __future__ import annotations

import re
import subprocess
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

OUTSIDE_DOCUMENTS = ("../shared", "SPEC_NOTES", "MAVLINK_NOTES")
"""Names of design notes that live outside the repository."""

CITATION = re.compile(r"docs/([A-Za-z0-9_./-]+\.md)#([A-Za-z0-9_-]+)")
FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")


def tracked_files() -> list[str]:
    """Paths of every git-tracked file, relative to the repository root."""
    out = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True
    ).stdout
    return [p for p in out.decode().split("\0") if p]


def read_text(rel: str) -> str | None:
    """The file's text, or None for a binary file or one missing from the work tree."""
    try:
        data = (ROOT / rel).read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        return None
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: inline markup reduced to its text, lower
    case, punctuation dropped (letters, digits, '_', '-' and spaces kept), spaces
    turned into '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML tags
    text = text.replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


@cache
def anchors_of(rel: str) -> frozenset[str]:
    """Every heading anchor of a Markdown file, with GitHub's -1, -2 for repeats."""
    text = read_text(rel) or ""
    seen: dict[str, int] = {}
    out: set[str] = set()
    in_fence = False
    for line in text.splitlines():
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        m = None if in_fence else HEADING.match(line)
        if m is None:
            continue
        base = github_anchor(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return frozenset(out)


def test_github_anchor_follows_githubs_rules() -> None:
    assert github_anchor("Decisions where the paper is silent") == (
        "decisions-where-the-paper-is-silent"
    )
    assert github_anchor("Frames: NED and ENU") == "frames-ned-and-enu"
    assert github_anchor("Sub-goals") == "sub-goals"
    assert github_anchor("The `corner_rule` option") == "the-corner_rule-option"
    assert github_anchor("A* and Dijkstra") == "a-and-dijkstra"


def test_no_file_outside_tests_cites_documents_outside_the_repository() -> None:
    offenders = []
    for rel in tracked_files():
        if rel.startswith("tests/"):
            continue
        text = read_text(rel)
        if text is None:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            for name in OUTSIDE_DOCUMENTS:
                if name in line:
                    offenders.append(f"{rel}:{lineno}: {name}")
    assert not offenders, "cite docs/ instead of outside documents:\n" + "\n".join(offenders)


def test_every_docs_anchor_citation_resolves() -> None:
    broken = []
    cited = 0
    for rel in tracked_files():
        text = read_text(rel)
        if text is None:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            for m in CITATION.finditer(line):
                cited += 1
                doc, anchor = f"docs/{m.group(1)}", m.group(2)
                where = f"{rel}:{lineno}: {m.group(0)}"
                if not (ROOT / doc).is_file():
                    broken.append(f"{where}: no file {doc}")
                elif anchor not in anchors_of(doc):
                    broken.append(f"{where}: no heading with anchor #{anchor} in {doc}")
    assert cited > 0, "no docs/*.md#anchor citation found: is the pattern still right?"
    assert not broken, "broken citations:\n" + "\n".join(broken)
