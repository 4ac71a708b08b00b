"""What every process of a run counted, gathered into its summary.

Each UAV process writes its counters (datagrams, and what it refused by
reason: malformed, unsigned, early, late, contested, lockstep) to
RUN_DIR/logs/uavN.json when it ends; `tsitl up` adds them to the ground's
summary.json, so nothing refused anywhere goes unseen (docs/SECURITY.md).
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from pathlib import Path
from typing import Any

from emulator.node import LeaderNode, MemberNode
from emulator.runtime.shells.lockstep import LockstepStats
from emulator.runtime.shells.shell import ShellStats
from ground.outputs.report import write_summary

__all__ = ["counters", "merge_counters"]

log = logging.getLogger(__name__)


def counters(node: LeaderNode | MemberNode, stats: ShellStats) -> dict[str, Any]:
    """What one UAV process counted: datagrams, what it refused and why."""
    out: dict[str, Any] = {
        "sent": stats.sent,
        "received": stats.received,
        "send_errors": stats.send_errors,
        "malformed": node.decoder.stats.malformed,
        "rejected": dict(node.decoder.stats.rejected + node.rejected),
    }
    if isinstance(node, LeaderNode):
        out.update(
            fixes=node.fixes, early=node.early, late=node.late, suspect_frames=node.suspect_frames
        )
    if isinstance(stats, LockstepStats):
        out["lockstep_rejected"] = stats.rejected
    return out


def merge_counters(run_dir: Path, names: list[str]) -> dict[str, int]:
    """Every process's counters (RUN_DIR/logs/NAME.json) into summary.json: ``processes``
    by name, and ``rejected_total`` by reason over all of them, lockstep's included
    (returned; {} when the ground wrote no summary)."""
    path = run_dir / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log.warning("no summary to add the processes' counters to: %s", exc)
        return {}
    processes: dict[str, Any] = {}
    total: Counter[str] = Counter(summary.get("rejected", {}))
    for name in names:
        try:
            counted = json.loads((run_dir / "logs" / f"{name}.json").read_text())
        except (OSError, ValueError):
            continue  # a process that did not end its run: its log says why
        processes[name] = counted
        total.update(counted.get("rejected", {}))
        total.update({f"lockstep {k}": v for k, v in counted.get("lockstep_rejected", {}).items()})
    lockstep = summary.get("lockstep", {})
    for key in ("rejected_by_clock", "rejected_by_ground"):
        total.update({f"lockstep {k}": v for k, v in lockstep.get(key, {}).items()})
    summary["processes"] = processes
    summary["rejected_total"] = refused = {k: v for k, v in sorted(total.items()) if v}
    write_summary(summary, path)
    return refused
