"""Every `tsitl` line of a shell block in README.md and docs/*.md is a command the real
parser takes, and the quick start's short ones run as written.

A shell block is a fenced block marked sh, bash, shell or console, or not marked
(``text`` blocks are synopses, with placeholders); a line ending in a backslash goes on
on the next; what follows `` #`` is a comment and a trailing ``&`` puts it in the
background.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from emulator.cli import _parser

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"", "sh", "bash", "shell", "console"}


def shell_lines(doc: Path) -> list[tuple[int, str]]:
    """(line number, command) of every `tsitl` line in ``doc``'s shell blocks."""
    out: list[tuple[int, str]] = []
    in_shell: bool | None = None  # None: outside any fence
    pending, start = "", 0
    for number, line in enumerate(doc.read_text().splitlines(), 1):
        fence = re.match(r"\s*```(\w*)", line)
        if fence:
            in_shell = None if in_shell is not None else fence.group(1) in SHELL
            continue
        if not in_shell:
            continue
        text = line.strip()
        if pending:  # a continued line keeps the number of its first
            text = f"{pending} {text}"
        else:
            start = number
        if text.endswith("\\"):
            pending = text[:-1].strip()
            continue
        pending = ""
        text = text.removeprefix("$ ")
        if text.startswith("tsitl "):
            out.append((start, text))
    return out


def argv_of(command: str) -> list[str]:
    """The arguments after `tsitl` (its comment and a trailing & dropped)."""
    words = shlex.split(command, comments=True)
    if words and words[-1] == "&":
        words.pop()
    return words[1:]


COMMANDS = [(doc, n, cmd) for doc in DOCS for n, cmd in shell_lines(doc)]


def test_the_docs_show_commands() -> None:
    assert len(COMMANDS) > 20
    assert any(d.name == "README.md" for d, _, _ in COMMANDS)


@pytest.mark.parametrize(
    ("doc", "line", "command"), COMMANDS, ids=[f"{d.name}:{n}" for d, n, _ in COMMANDS]
)
def test_every_documented_command_parses(doc: Path, line: int, command: str) -> None:
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            _parser().parse_args(argv_of(command))
    except SystemExit as exc:
        assert exc.code == 0, f"{doc.name}:{line}: {command}\n{err.getvalue()}"


def test_a_synopsis_with_placeholders_does_not_parse() -> None:
    """What the test above would catch: a bracketed synopsis is no command."""
    with contextlib.redirect_stderr(io.StringIO()), pytest.raises(SystemExit):
        _parser().parse_args(argv_of("tsitl up [--duration S] [--speedup X]"))


def _readme_quick_start() -> list[str]:
    """The `tsitl` commands of README's first shell block after "## Quick start"."""
    readme = ROOT / "README.md"
    lines = readme.read_text().splitlines()
    opens = lines.index("```sh", lines.index("## Quick start"))
    closes = lines.index("```", opens + 1)
    return [cmd for n, cmd in shell_lines(readme) if opens < n <= closes]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_quick_start_runs_as_written(tmp_path: Path) -> None:
    """After make demo: report, replay and a minute of two-way-ekf in lockstep, as
    README writes them, in a directory of their own (a fresh runs/, the scenarios).
    The demo itself is make's (two minutes): a 10 s flight laid out as its directory
    stands in for it, runs/latest pointing there."""
    (tmp_path / "scenarios").symlink_to(ROOT / "emulator" / "scenarios")
    commands = _readme_quick_start()
    assert [argv_of(c)[0] for c in commands] == ["report", "replay", "up"], commands
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    tsitl = [sys.executable, "-m", "emulator.cli"]
    flight = tmp_path / "runs" / "demo" / "flight"
    subprocess.run(
        [*tsitl, "simulate", "--duration", "10", "--run-dir", str(flight)],
        cwd=tmp_path, env=env, check=True, capture_output=True,
    )  # fmt: skip
    (tmp_path / "runs" / "latest").unlink(missing_ok=True)
    (tmp_path / "runs" / "latest").symlink_to("demo")
    for command in commands:
        done = subprocess.run(
            [*tsitl, *argv_of(command)],
            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240, check=False,
        )  # fmt: skip
        assert done.returncode == 0, f"{command}\n{done.stdout}\n{done.stderr}"
        if argv_of(command)[0] == "report":  # the page README names
            assert (flight / "report.html").exists()
        if argv_of(command)[0] == "replay":
            assert "a new one, as expected" in done.stdout
        if argv_of(command)[0] == "up":
            assert "summary: frames 600" in done.stdout, done.stdout
