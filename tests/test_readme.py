"""README's usage lines and methods table are the parser's and the registry's."""

from __future__ import annotations

from pathlib import Path

from emulator.cli.usage import BEGIN, END, METHODS_BEGIN, methods_block, usage_block

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()

#: a newcomer reads it to the end
MAX_LINES = 400


def test_the_usage_lines_are_the_parsers() -> None:
    block = README.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert block == usage_block().strip(), "python -m emulator.cli.usage --write README.md"


def test_the_methods_are_the_registrys() -> None:
    assert METHODS_BEGIN + "\n" + methods_block() in README


def test_the_readme_starts_with_the_two_commands_and_stays_short() -> None:
    lines = README.splitlines()
    assert len(lines) <= MAX_LINES
    head = "\n".join(lines[:6])
    assert "make demo" in head and "make test" in head


def test_every_link_of_the_docs_leads_somewhere() -> None:
    import re

    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", doc.read_text()):
            assert (doc.parent / target).exists(), f"{doc.name}: {target}"
