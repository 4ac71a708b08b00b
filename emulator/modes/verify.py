"""Reference digests: what every machine must get for the shipped scenarios.

``emulator/scenarios/digests.toml`` holds, for each shipped scenario, the
digest of its first 60 s flown in memory with the scenario's own seed and
method, and the digest of the whole paper flight; each entry carries the
command that makes it. `tsitl verify` flies them again and says MATCH or
DIFFER with both values; `tsitl verify --write` makes the file anew (a change
that moves a digest on purpose says so in its commit). A run's digest is the
SHA-256 of its per-fix errors (ground/outputs/report.py), so equal digests mean
equal numbers to the last bit.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import importlib.resources
import logging
import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emulator.modes.simulate import simulate
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario, shipped_scenarios
from emulator.runtime.run.options import SimulateOptions
from emulator.truth.config import ConfigError, read_toml

__all__ = [
    "QUICK_DURATION_S",
    "REFERENCE_FILE",
    "Reference",
    "Verdict",
    "digest_of",
    "digests",
    "load_references",
    "reference_verdict",
    "verify",
    "write_references",
]

log = logging.getLogger(__name__)

#: the reference file, shipped with the scenarios
REFERENCE_FILE = Path(str(importlib.resources.files("emulator.scenarios") / "digests.toml"))
#: every shipped scenario is flown this long for its reference
QUICK_DURATION_S = 60.0
#: a SHA-256 in hex
DIGEST_HEX = 64
#: ... and these are flown whole as well
WHOLE_FLIGHTS = ("paper.toml",)


@dataclass(frozen=True)
class Reference:
    """One reference run: a shipped scenario, flown ``duration_s`` (None: whole), and its digest."""

    scenario: str
    duration_s: float | None
    digest: str

    @property
    def label(self) -> str:
        length = "whole flight" if self.duration_s is None else f"{self.duration_s:g} s"
        return f"{self.scenario} {length}"

    @property
    def command(self) -> str:
        """The command that makes this digest (it prints ``digest ...``)."""
        tail = "" if self.duration_s is None else f" --duration {self.duration_s:g}"
        return f"tsitl simulate --scenario scenarios/{self.scenario}{tail}"

    @property
    def quick(self) -> bool:
        return self.duration_s is not None


@dataclass(frozen=True)
class Verdict:
    """A reference flown again: its digest now, and whether it is the reference's."""

    reference: Reference
    digest: str

    @property
    def match(self) -> bool:
        return self.digest == self.reference.digest

    def line(self) -> str:
        word = "MATCH " if self.match else "DIFFER"
        ref = self.reference
        if self.match:
            return f"{word} {ref.label:<32} {self.digest[:16]}"
        return (
            f"{word} {ref.label:<32} reference {ref.digest[:16]}, this machine {self.digest[:16]}"
        )


def digest_of(scenario: str, duration_s: float | None) -> str:
    """The digest of shipped ``scenario`` flown in memory for ``duration_s`` (None: whole)."""
    path = Path(str(importlib.resources.files("emulator.scenarios") / scenario))
    with tempfile.TemporaryDirectory(prefix="tsitl-verify-") as tmp:
        opts = SimulateOptions(
            scenario=path,
            duration_s=duration_s,
            run_dir=Path(tmp) / "run",
            command=Reference(scenario, duration_s, "").command,
        )
        summary = simulate(opts, plots=False)
    return str(summary["digest"])


def load_references(path: Path = REFERENCE_FILE) -> list[Reference]:
    """The references in ``path``; a malformed entry is a ConfigError naming it."""
    table = read_toml(path)
    runs = table.get("run")
    if not isinstance(runs, list) or not runs:
        raise ConfigError(str(path), "run", "expected [[run]] tables, found none")
    out = []
    for i, run in enumerate(runs):
        where = f"run[{i}]"
        if not isinstance(run, dict):
            raise ConfigError(str(path), where, "expected a table")
        scenario, digest = run.get("scenario"), run.get("digest")
        duration = run.get("duration_s", None)
        if not isinstance(scenario, str) or scenario not in shipped_scenarios():
            raise ConfigError(str(path), f"{where}.scenario", f"{scenario!r} is not shipped")
        if not isinstance(digest, str) or len(digest) != DIGEST_HEX:
            raise ConfigError(str(path), f"{where}.digest", f"expected {DIGEST_HEX} hex digits")
        if duration is not None and not isinstance(duration, int | float):
            raise ConfigError(str(path), f"{where}.duration_s", f"{duration!r} is not a number")
        out.append(Reference(scenario, None if duration is None else float(duration), digest))
    return out


def _fly(ref: Reference) -> str:
    return digest_of(ref.scenario, ref.duration_s)


def _parallel(
    refs: list[Reference], workers: int | None, done: Callable[[int, str], None]
) -> list[str]:
    """Fly ``refs`` on up to ``workers`` processes; ``done(i, digest)`` as each ends."""
    out = [""] * len(refs)
    n = max(1, min(workers or os.cpu_count() or 1, len(refs)))
    if n == 1:
        for i, ref in enumerate(refs):
            out[i] = _fly(ref)
            done(i, out[i])
        return out
    with concurrent.futures.ProcessPoolExecutor(max_workers=n) as pool:
        futures = {pool.submit(_fly, ref): i for i, ref in enumerate(refs)}
        for fut in concurrent.futures.as_completed(futures):
            i = futures[fut]
            out[i] = fut.result()
            done(i, out[i])
    return out


def verify(
    refs: Iterable[Reference],
    *,
    workers: int | None = None,
    done: Callable[[Verdict], None] | None = None,
) -> list[Verdict]:
    """Fly every reference again; a verdict each, in the references' order."""
    todo = list(refs)

    def report(i: int, digest: str) -> None:
        if done is not None:
            done(Verdict(todo[i], digest))

    return [Verdict(r, d) for r, d in zip(todo, _parallel(todo, workers, report), strict=True)]


def digests(duration_s: float, *, workers: int | None = None) -> dict[str, str]:
    """The digest of every shipped scenario flown ``duration_s`` in memory, by file name."""
    names = shipped_scenarios()
    refs = [Reference(name, duration_s, "") for name in names]
    return dict(zip(names, _parallel(refs, workers, lambda i, d: None), strict=True))


def write_references(path: Path = REFERENCE_FILE, *, workers: int | None = None) -> list[Reference]:
    """Fly every shipped scenario (60 s) and the whole paper flight; write ``path``."""
    todo = [Reference(name, QUICK_DURATION_S, "") for name in shipped_scenarios()]
    todo += [Reference(name, None, "") for name in WHOLE_FLIGHTS]
    flown = _parallel(todo, workers, lambda i, d: None)
    refs = [Reference(r.scenario, r.duration_s, d) for r, d in zip(todo, flown, strict=True)]
    lines = [
        "# Reference digests of the shipped scenarios, flown in memory with each scenario's",
        "# own seed and method. Checked by `tsitl verify` (and by make demo for its flight);",
        "# made by `tsitl verify --write`. Each entry's command prints the same digest.",
        "",
    ]
    for r in refs:
        lines += ["[[run]]", f'scenario = "{r.scenario}"']
        if r.duration_s is not None:
            lines.append(f"duration_s = {r.duration_s:g}")
        lines += [f'command = "{r.command}"', f'digest = "{r.digest}"', ""]
    path.write_text("\n".join(lines))
    log.info("wrote %d reference digests to %s", len(refs), path)
    return refs


def reference_verdict(record: dict[str, Any], summary: dict[str, Any]) -> tuple[str, str]:
    """A run's digest (its store's run record and its summary) against the shipped
    reference of its scenario and length: MATCH, DIFFER or NONE, and the sentence why."""

    path = Path(str(record.get("scenario_path", "")))
    name = path.name
    shipped = DEFAULT_SCENARIO.parent / name
    if name not in shipped_scenarios() or not shipped.is_file():
        return "NONE", f"no shipped reference: {name or 'the scenario'} is not a shipped scenario"
    sha = hashlib.sha256(shipped.read_bytes()).hexdigest()
    if record.get("scenario_sha256") != sha:
        return "NONE", f"no shipped reference: this {name} is not the shipped file"
    scenario = load_scenario(shipped)
    words = str(record.get("command", "")).split()
    changed = [
        *(["its seed"] if record.get("seed") != scenario.seed else []),
        *(["its method"] if record.get("method") != scenario.fix.method else []),
        *([f"it starts at {record['start_s']:g} s"] if record.get("start_s") else []),
        *(f"it sets {f}" for f in ("--k", "--model", "--align", "--no-align") if f in words),
    ]
    if changed:
        return (
            "NONE",
            f"no shipped reference: the run is not {name} as shipped ({', '.join(changed)})",
        )
    length = record.get("duration_s")
    refs = [r for r in load_references() if r.scenario == name and r.duration_s == length]
    if not refs:
        span = "the whole flight" if length is None else f"{length:g} s"
        return "NONE", f"no shipped reference for {name} flown {span}"
    ref, got = refs[0], str(summary.get("digest", ""))
    if got == ref.digest:
        return "MATCH", f"digest {got[:16]} is the shipped reference for {ref.label}"
    return "DIFFER", (
        f"digest {got[:16]} differs from the shipped reference {ref.digest[:16]} for "
        f"{ref.label}: see README, Troubleshooting"
    )
