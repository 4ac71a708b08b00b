"""The run's summary (summary.json) and plots, from the stored fixes."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from emulator.truth.geodesy import ecef2geodetic, ecef2local_en
from ground.monitor import FixRow, lost_slots
from protocol.status import FixStatus

__all__ = [
    "SummaryError",
    "check_invariants",
    "digest",
    "lost_slot_warnings",
    "plot_run",
    "summarise",
    "unexplained_lost_slots",
    "write_summary",
]

log = logging.getLogger(__name__)


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend, imported when a plot is drawn: at the
    top it cost every UAV process 0.3 s of start-up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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


def unexplained_lost_slots(
    rows: list[FixRow], members: int, frame_s: float, windows: list[dict[str, Any]]
) -> int:
    """Member slots lost in frames that no fault window of the run covers.

    The scenario's faults (jamming, a lost member, a link failure) drop beacons
    on purpose, the same in every run of one seed; a slot lost outside every
    window was lost by the host (a paced run that fell behind, a full socket
    buffer). Frames without any row are not counted here (see ``lost_slots``).
    """
    spans = [(float(w["start_s"]), float(w["end_s"])) for w in windows]
    lost = 0
    for r in rows:
        t = r.frame * frame_s
        if not any(a <= t < b for a, b in spans):
            lost += lost_slots(members, r.members_heard)
    return lost


def lost_slot_warnings(lost_unexplained: int, lost_total: int, slots: int) -> list[str]:
    """What a newcomer must be told about a run that lost slots (none: an empty list)."""
    if lost_unexplained <= 0:
        return []
    share = 100.0 * lost_unexplained / slots if slots else 0.0
    return [
        f"This run lost {lost_unexplained:,} of its {slots:,} member slots ({share:.2g} %) "
        "that no fault of the scenario explains: this machine did not keep up with the pace "
        f"({lost_total:,} lost in all). Those frames were solved from fewer ranges than "
        "planned, so the digest is not comparable with other runs or with the reference "
        "(tsitl verify). Fly it again in lockstep (--lockstep; make demo does), or at a lower "
        "--speedup."
    ]


def _horizontal(rows: list[FixRow]) -> np.ndarray:
    """Horizontal errors, m: sqrt(e^2 + n^2) (the C library's hypot differs by CPU)."""
    e = np.array([r.err_e_m for r in rows])
    n = np.array([r.err_n_m for r in rows])
    return np.asarray(np.sqrt(e * e + n * n))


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
    h = _horizontal(rows)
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
    all_windows = list(windows or [])
    unexplained = unexplained_lost_slots(rows, members, frame_s, all_windows)
    unexplained += members * max(0, flown - unseen - seen)  # frames whose fix never came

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
        "lost_slots_unexplained": int(unexplained),
        "estimator_errors": sum(1 for r in rows if r.status & FixStatus.ESTIMATOR_ERROR),
        "suspect_frames": sum(1 for r in rows if r.status & FixStatus.SUSPECT),
        "warnings": lost_slot_warnings(unexplained, int(lost), members * observed),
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


#: error.png clips its axis here: this quantile of the |error| components, times the margin
CLIP_QUANTILE, CLIP_MARGIN = 0.99, 1.5
#: errors below these are drawn in micrometres, millimetres
UM_BELOW_M, MM_BELOW_M = 1e-4, 0.1


def _units(limit_m: float) -> tuple[float, str]:
    """The scale and unit that make an axis of +-``limit_m`` read in plain numbers."""
    if limit_m < UM_BELOW_M:
        return 1e6, "µm"
    if limit_m < MM_BELOW_M:
        return 1e3, "mm"
    return 1.0, "m"


def _plot_error(ok: list[FixRow], path: Path) -> Path:
    """East, north, up error on a linear axis clipped at the steady level, the points
    beyond it marked at the edge; below, the first 10 s at full scale (the start-up)."""
    plt = _pyplot()
    fig, (ax, ax0) = plt.subplots(2, 1, figsize=(10, 6.5), height_ratios=(2, 1))
    if ok:
        t = np.array([r.t_s for r in ok])
        parts = [("err_e_m", "east"), ("err_n_m", "north"), ("err_u_m", "up")]
        values = np.array([[getattr(r, n) for r in ok] for n, _ in parts])
        limit = float(np.quantile(np.abs(values), CLIP_QUANTILE)) * CLIP_MARGIN or 1e-9
        scale, unit = _units(limit)
        for v, (_, lab) in zip(values, parts, strict=True):
            (line,) = ax.plot(t, np.clip(v, -limit, limit) * scale, lw=0.8, label=lab)
            out = np.abs(v) > limit
            if np.any(out):
                edge = np.sign(v[out]) * limit * scale
                ax.plot(t[out], edge, "^", ms=3, color=line.get_color())
        beyond = int(np.sum(np.abs(values) > limit))
        ax.set_ylim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax.set_ylabel(f"fix error, {unit}")
        if beyond:
            ax.text(
                0.01, 0.97, f"axis clipped at +-{limit:.3g} m: {beyond} values beyond (triangles)",
                transform=ax.transAxes, va="top", fontsize=8,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"},
            )  # fmt: skip
        start = t < t[0] + 10.0
        for v, (_, lab) in zip(values, parts, strict=True):
            ax0.plot(t[start], v[start], lw=0.8, label=lab)
        ax0.set_title("the first 10 s at full scale (the start-up)")
    ax.set_title("Telemetric fix error of the leader (like the paper's Figure 10)")
    ax0.set_xlabel("t, s")
    ax0.set_ylabel("m")
    for a in (ax, ax0):
        a.grid(True, alpha=0.3)
    ax.legend(fontsize=8, ncol=3, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_tracks(ok: list[FixRow], path: Path) -> Path:
    """The track in local east/north (equal aspect), and the fix minus truth, zoomed."""
    plt = _pyplot()
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(12, 5.5), width_ratios=(3, 2))
    if ok:
        truth = np.array([(r.true_x_m, r.true_y_m, r.true_z_m) for r in ok])
        fix = np.array([(r.x_m, r.y_m, r.z_m) for r in ok])
        origin = ecef2geodetic(truth[0])
        en_truth = ecef2local_en(truth, *origin) / 1e3
        en_fix = ecef2local_en(fix, *origin) / 1e3
        ax.plot(en_truth[:, 0], en_truth[:, 1], "-", lw=3, color="0.6", label="truth")
        ax.plot(en_fix[:, 0], en_fix[:, 1], "-", lw=0.8, color="tab:red", label="fix")
        en = np.array([(r.err_e_m, r.err_n_m) for r in ok])
        limit = float(np.quantile(np.abs(en), CLIP_QUANTILE)) * CLIP_MARGIN or 1e-9
        scale, unit = _units(limit)
        sc = ax_err.scatter(
            *(np.clip(en, -limit, limit) * scale).T, c=[r.t_s for r in ok], s=3, cmap="viridis"
        )
        fig.colorbar(sc, ax=ax_err, label="t, s")
        ax_err.set_xlim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax_err.set_ylim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax_err.set_aspect("equal")
        beyond = int(np.sum(np.any(np.abs(en) > limit, axis=1)))
        ax_err.set_title("fix minus truth" + (f" ({beyond} beyond, at the edge)" if beyond else ""))
        ax_err.set_xlabel(f"east error, {unit}")
        ax_err.set_ylabel(f"north error, {unit}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east, km")
    ax.set_ylabel("north, km")
    ax.set_title("Leader: truth and telemetric fix, local east/north")
    ax.legend()
    for a in (ax, ax_err):
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_run(rows: list[FixRow], out_dir: Path) -> list[Path]:
    """error.png, tracks.png and consistency.png of a run's rows."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ok = [r for r in rows if r.available]
    return [
        _plot_error(ok, out_dir / "error.png"),
        _plot_tracks(ok, out_dir / "tracks.png"),
        _plot_consistency(ok, out_dir / "consistency.png"),
    ]


def _plot_consistency(ok: list[FixRow], path: Path) -> Path:
    """Horizontal and vertical error against the fix's own 1- and 3-sigma, over time."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    rows = [r for r in ok if np.isfinite(r.sigma_h_m)]
    if rows:
        t = np.array([r.t_s for r in rows])
        parts = (
            (
                _horizontal(rows),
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
