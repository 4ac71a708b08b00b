"""The usage lines of every ``tsitl`` command, as README's "Command line" shows them.

``python -m emulator.cli.usage`` prints the block; ``--write README.md``
replaces the block between its markers; tests/test_readme.py keeps them equal.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from emulator.cli import _parser

__all__ = ["BEGIN", "END", "METHODS_BEGIN", "WIDTH", "methods_block", "usage_block"]

BEGIN = "<!-- usage: python -m emulator.cli.usage --write README.md -->"
END = "<!-- end of usage -->"
METHODS_BEGIN = "<!-- methods: python -m emulator.cli.usage --write README.md -->"
METHODS_END = "<!-- end of methods -->"
#: the terminal width the block is formatted for
WIDTH = 100


def usage_block() -> str:
    """Every subcommand's usage, in the parser's order, formatted ``WIDTH`` wide."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(WIDTH + 2)  # argparse leaves two columns
    try:
        parser = _parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        lines = [p.format_usage().strip() for p in sub.choices.values()]
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    return "```text\n" + "\n".join(lines) + "\n```\n"


def methods_block() -> str:
    """The registry's methods as a table: name, the ranging modes it uses, what it is."""
    from emulator.fix.registry import BUILTIN, describe

    rows = ["| method | ranging modes | what it is |", "|---|---|---|"]
    rows += [f"| `{n}` | {modes} | {summary} |" for n, modes, summary in describe() if n in BUILTIN]
    return "\n".join(rows) + "\n"


def _replace(text: str, begin: str, end: str, block: str, path: Path) -> str:
    head, found, rest = text.partition(begin)
    if not found:
        raise SystemExit(f"{path}: no {begin!r} marker")
    _, _, tail = rest.partition(end)
    return head + begin + "\n" + block + end + tail


def _write(path: Path) -> None:
    text = _replace(path.read_text(), BEGIN, END, usage_block(), path)
    text = _replace(text, METHODS_BEGIN, METHODS_END, methods_block(), path)
    path.write_text(text)
    print(f"wrote the usage and methods blocks of {path}")


if __name__ == "__main__":
    args = sys.argv[1:]
    if args[:1] == ["--write"] and len(args) == len(["--write", "FILE"]):
        _write(Path(args[1]))
    else:
        print(usage_block(), end="")
