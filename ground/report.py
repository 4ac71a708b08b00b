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


def _consistency(ok: list[FixRow]) -> dict[str, float | None]:
    """The fixes' errors against their own stated 1-sigma (the estimator's covariance)."""
    rows = [r for r in ok if np.isfinite(r.sigma_h_m) and np.isfinite(r.sigma_v_m)]
    if not rows:
        return {"sigma_h_median_m": None, "sigma_v_median_m": None, "within_3sigma_h": None}
    h = np.hypot([r.err_e_m for r in rows], [r.err_n_m for r in rows])
    sigma_h = np.array([r.sigma_h_m for r in rows])
    return {
        "sigma_h_median_m": float(np.median(sigma_h)),
        "sigma_v_median_m": float(np.median([r.sigma_v_m for r in rows])),
        # for a 2-D Gaussian with this covariance, 3 sigma_h holds about 98.9%
        "within_3sigma_h": float(np.mean(h <= 3.0 * sigma_h)),
    }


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
        **_consistency(ok),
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
    paths.append(_plot_consistency(ok, out_dir / "consistency.png"))
    return paths


def _plot_consistency(ok: list[FixRow], path: Path) -> Path:
    """Horizontal and vertical error against the fix's own 1- and 3-sigma, over time."""
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    rows = [r for r in ok if np.isfinite(r.sigma_h_m)]
    if rows:
        t = np.array([r.t_s for r in rows])
        parts = (
            (
                np.hypot([r.err_e_m for r in rows], [r.err_n_m for r in rows]),
                "sigma_h_m",
                "horizontal",
            ),
            (np.abs([r.err_u_m for r in rows]), "sigma_v_m", "vertical"),
        )
        for ax, (err, key, label) in zip(axes, parts, strict=True):
            sigma = np.array([getattr(r, key) for r in rows])
            ax.fill_between(t, 0.0, 3.0 * sigma, color="tab:blue", alpha=0.15, label="3 sigma")
            ax.plot(t, sigma, color="tab:blue", lw=0.8, label="1 sigma")
            ax.plot(t, err, ".", color="tab:red", ms=1.5, label=f"|{label} error|")
            ax.set_ylabel(f"{label}, m")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="upper right")
    axes[0].set_title("The fix against its own covariance (the estimator's 1 and 3 sigma)")
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
