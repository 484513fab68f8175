"""The repository stands alone: nothing cites a document outside it, and every
docs/ page and paper-reading section the code and README cite exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [ROOT / "README.md", *sorted(ROOT.glob("docs/*.md")), *sorted(ROOT.glob("missions/**/*.json"))] + [
    f for d in ("gcs", "sitl_stub", "px4wire", "tests", "benchmarks") for f in sorted((ROOT / d).rglob("*.py"))]
# documents that live beside the project's development checkout, not in a user's clone
OUTSIDE = re.compile(r"\bNOTES\b|DESIGN\.md|PX4-OFFBOARD|\.\./shared|shared/paper|shared/conventions")
CITED_DOC = re.compile(r"docs/([\w-]+\.md)")
CITED_SECTION = re.compile(r"docs/paper-reading\.md §(\d+)(?:-(\d+))?")


def _texts():
    for f in SOURCES:
        if f != Path(__file__).resolve():
            yield f, f.read_text()


def test_nothing_cites_a_document_outside_the_repository():
    hits = [f"{f.relative_to(ROOT)}:{n}: {line.strip()[:80]}" for f, text in _texts()
            for n, line in enumerate(text.splitlines(), 1) if OUTSIDE.search(line)]
    assert not hits, "\n".join(hits)


def test_every_cited_docs_page_and_paper_section_exists():
    sections = {int(m) for m in re.findall(r"^## (\d+)\. ", (ROOT / "docs/paper-reading.md").read_text(), re.M)}
    assert sections == set(range(1, 11))
    missing = []
    for f, text in _texts():
        missing += [f"{f.relative_to(ROOT)} cites docs/{d}" for d in CITED_DOC.findall(text)
                    if not (ROOT / "docs" / d).exists()]
        for a, b in CITED_SECTION.findall(text):
            missing += [f"{f.relative_to(ROOT)} cites §{k}" for k in range(int(a), int(b or a) + 1)
                        if k not in sections]
    assert not missing, "; ".join(missing)


def test_the_check_would_see_an_outside_citation():
    assert OUTSIDE.search("see ../shared/paper/NOTES.md") and OUTSIDE.search("(DESIGN.md lesson 4)")
    assert not OUTSIDE.search("docs/paper-reading.md §4")
