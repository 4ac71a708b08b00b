"""The run's summary (summary.json) and plots, from the stored fixes."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from emulator.truth.geodesy import ecef2geodetic, ecef2local_en
from ground.monitor import FixRow, lost_slots

__all__ = ["SummaryError", "check_invariants", "digest", "plot_run", "summarise", "write_summary"]

log = logging.getLogger(__name__)


def digest(rows: list[FixRow]) -> str:
    """SHA-256 of the per-fix errors in frame order: equal runs, equal digests."""
    h = hashlib.sha256()
    for r in sorted(rows, key=lambda r: r.frame):
        h.update(f"{r.frame}:{r.err_e_m!r}:{r.err_n_m!r}:{r.err_u_m!r}:{r.bias_err_m!r};".encode())
    return h.hexdigest()


def _window(rows: list[FixRow], frame_s: float, start_s: float, end_s: float) -> dict[str, Any]:
    """Availability and error over the frames whose epoch lies in [start, end)."""
    first, last = int(np.ceil(start_s / frame_s - 1e-9)), int(np.ceil(end_s / frame_s - 1e-9))
    inside = [r for r in rows if first <= r.frame < last]
    ok = np.array([r.err_m for r in inside if r.available])
    bias = np.array([r.bias_err_m for r in inside if r.available])
    return {
        "frames": len(inside),
        "availability": (len(ok) / len(inside)) if inside else None,
        "error_mean_m": float(ok.mean()) if ok.size else None,
        "error_rms_m": float(np.sqrt(np.mean(ok**2))) if ok.size else None,
        "error_p95_m": float(np.quantile(ok, 0.95)) if ok.size else None,
        "bias_error_rms_m": float(np.sqrt(np.mean(bias**2))) if bias.size else None,
    }


class SummaryError(RuntimeError):
    """A summary that cannot be true (more fixes than frames, say): never written."""


def check_invariants(summary: dict[str, Any]) -> None:
    """Raise :class:`SummaryError` unless the counts of a summary are consistent."""
    frames, fixes, reported = summary["frames"], summary["fixes"], summary["frames_reported"]
    availability = summary["availability"]
    problems = []
    missed = summary.get("frames_missed_by_ground", 0)
    if not 0 <= fixes <= reported <= frames - missed <= summary["frames_planned"]:
        problems.append(
            f"expected 0 <= fixes ({fixes}) <= frames_reported ({reported}) <= frames ({frames})"
            f" <= frames_planned ({summary['frames_planned']})"
        )
    if not 0.0 <= availability <= 1.0:
        problems.append(f"availability {availability} outside [0, 1]")
    if summary["lost_slots"] < 0:
        problems.append(f"lost_slots {summary['lost_slots']} < 0")
    if problems:
        raise SummaryError("; ".join(problems))


def summarise(
    rows: list[FixRow],
    *,
    expected_frames: int,
    members: int,
    seed: int,
    method: str,
    windows: list[dict[str, Any]] | None = None,
    frame_s: float = 0.1,
    frames_flown: int | None = None,
    first_frame: int = 0,
    missed: set[int] | None = None,
) -> dict[str, Any]:
    """The run's summary; ``windows`` (kind, start_s, end_s) add per-fault-window figures.

    ``frames_flown``: how many of the ``expected_frames`` (from ``first_frame``)
    were due when the run ended (all of them unless it was cut short); frames
    with a row count as flown whenever their row came. Only flown frames count
    in ``frames``, ``lost_slots`` and ``availability``. ``missed``: frames the
    ground could not see (it was down): reported apart, neither lost nor a fix.
    """
    due = expected_frames if frames_flown is None else frames_flown
    rows = [r for r in rows if first_frame <= r.frame < first_frame + expected_frames]
    seen = len(rows)
    flown = due + sum(1 for r in rows if r.frame >= first_frame + due)
    unseen = sum(1 for f in (missed or set()) if first_frame <= f < first_frame + flown)
    ok = [r for r in rows if r.available]
    err = np.array([r.err_m for r in ok])
    bias = np.array([r.bias_err_m for r in ok])
    lost = sum(lost_slots(members, r.members_heard) for r in rows)
    lost += members * max(0, flown - unseen - seen)
    observed = flown - unseen

    def stat(fn: Any, a: np.ndarray) -> float | None:
        return float(fn(a)) if a.size else None

    summary = {
        "complete": flown == expected_frames,
        "frames": flown,
        "frames_planned": expected_frames,
        "frames_reported": seen,
        "frames_missed_by_ground": unseen,
        "fixes": len(ok),
        "lost_slots": int(lost),
        "availability": len(ok) / observed if observed else 0.0,
        "error_mean_m": stat(np.mean, err),
        "error_var_m2": stat(np.var, err),
        "error_rms_m": stat(lambda a: np.sqrt(np.mean(a**2)), err),
        "error_p95_m": stat(lambda a: np.quantile(a, 0.95), err),
        "error_max_m": stat(np.max, err),
        "bias_error_rms_m": stat(lambda a: np.sqrt(np.mean(a**2)), bias),
        "seed": seed,
        "method": method,
        "digest": digest(rows),
        "fault_windows": [
            {**w, **_window(rows, frame_s, float(w["start_s"]), float(w["end_s"]))}
            for w in (windows or [])
        ],
    }
    check_invariants(summary)
    return summary


def write_summary(summary: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + "\n")
    log.info("wrote %s", path)


def plot_run(rows: list[FixRow], out_dir: Path) -> list[Path]:
    """The error over time (like Figure 10) and the truth and fix tracks."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r.available]
    paths = []
    fig, ax = plt.subplots(figsize=(10, 4.5))
    if ok:
        t = np.array([r.t_s for r in ok])
        for name, lab in (("err_e_m", "east"), ("err_n_m", "north"), ("err_u_m", "up")):
            ax.plot(t, [getattr(r, name) for r in ok], lw=0.8, label=lab)
        ax.plot(t, [r.err_m for r in ok], color="red", lw=1.2, label="|error|")
        ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("t, s")
    ax.set_ylabel("fix error, m")
    ax.set_title("Telemetric fix error of the leader (like the paper's Figure 10)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=4)
    fig.tight_layout()
    paths.append(out_dir / "error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 6))
    if ok:
        truth = np.array([(r.true_x_m, r.true_y_m, r.true_z_m) for r in ok])
        fix = np.array([(r.x_m, r.y_m, r.z_m) for r in ok])
        origin = ecef2geodetic(truth[0])
        for arr, lab, style in ((truth, "truth", "-"), (fix, "fix", ".")):
            en = ecef2local_en(arr, *origin) / 1e3
            ax.plot(en[:, 0], en[:, 1], style, ms=2, lw=1, label=lab)
    ax.set_xlabel("east, km")
    ax.set_ylabel("north, km")
    ax.set_title("Leader: truth and telemetric fix")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "tracks.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
