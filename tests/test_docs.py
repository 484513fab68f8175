"""The repository stands alone: nothing cites a document outside it, and every
docs/ page and paper-reading section the code and README cite exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [ROOT / "README.md", *sorted(ROOT.glob("docs/**/*.md")), *sorted(ROOT.glob("missions/**/*.json"))] + [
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


COMMAND = re.compile(r"`((?:gcs|sitl-stub|make) [^`]+|(?:\.venv/bin/python )?benchmarks/\w+\.py[^`]*)`")


def _subparsers():
    """{command: its option strings} for gcs's subcommands."""
    import argparse

    from gcs.cli import _parser

    action = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: set(sub._option_string_actions) for name, sub in action.choices.items()}


def _stub_options():
    from sitl_stub.cli import parser

    return set(parser()._option_string_actions)


def unknown_commands(text: str, subs: dict, stub: set, make_targets: set) -> list[str]:
    """Every command named in backticks in text whose command, subcommand, option or file
    does not exist."""
    bad = []
    for cmd in COMMAND.findall(text):
        words = cmd.replace("\\", " ").split()
        if words[0] == ".venv/bin/python":
            words = words[1:]
        options = {w.split("=")[0] for w in words if w.startswith("--")}
        if words[0] == "make":
            known, ok = set(), words[1] in make_targets
        elif words[0] == "gcs":
            known = subs.get(words[1], set()) | {"--help", "--version"}
            ok = words[1] in subs or words[1] in ("--version", "--help")
        elif words[0] == "sitl-stub":
            known, ok = stub, True
        else:
            script = ROOT / words[0]
            ok = script.exists()
            source = script.read_text() if ok else ""
            known = {o for o in options if f'"{o}"' in source}
        bad += [cmd] if not ok else [f"{cmd}: {o}" for o in sorted(options - known)
                                    if not o.startswith("--stub-arg") and o != "--"]
    return bad


def test_every_command_the_readme_and_docs_name_exists_with_its_options():
    """A figure names the command that produced it; that command, its subcommand and its
    options exist (a renamed option or a benchmark that is gone fails here)."""
    subs, stub = _subparsers(), _stub_options()
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
    bad = []
    for f in [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted(ROOT.glob("docs/**/*.md"))]:
        bad += [f"{f.relative_to(ROOT)}: {b}" for b in unknown_commands(f.read_text(), subs, stub, targets)]
    assert not bad, "\n".join(bad)
    assert unknown_commands("`gcs fly M.json --no-such-option`", subs, stub, targets)
    assert unknown_commands("`benchmarks/gone.py --x 1`", subs, stub, targets)
    assert unknown_commands("`gcs flyy M.json`", subs, stub, targets)
