"""The run's summary (summary.json) and plots, from the stored fixes."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ground.core.monitor import FixRow, MemberRow, lost_slots
from ground.outputs.figures import plot_members, plot_run
from protocol.status import FixStatus

__all__ = [
    "SummaryError",
    "check_invariants",
    "digest",
    "frames_touched",
    "lost_slot_warnings",
    "plot_members",
    "plot_run",
    "summarise",
    "summarise_members",
    "unexplained_lost_slots",
    "write_summary",
]

log = logging.getLogger(__name__)


def digest(rows: list[FixRow]) -> str:
    """SHA-256 of the per-fix errors in frame order: equal runs, equal digests."""
    h = hashlib.sha256()
    for r in sorted(rows, key=lambda r: r.frame):
        h.update(f"{r.frame}:{r.err_e_m!r}:{r.err_n_m!r}:{r.err_u_m!r}:{r.bias_err_m!r};".encode())
    return h.hexdigest()


def frames_touched(start_s: float, end_s: float, frame_s: float) -> range:
    """The frames a fault window [start, end) touches: every frame whose span
    [f T, (f + 1) T) overlaps it, so the frame a fault starts or ends inside counts
    (a command taken mid-frame drops the rest of that frame's slots). An instant
    (start == end, a clock step) touches the frame it falls in."""
    first = int(np.floor(start_s / frame_s + 1e-9))
    last = int(np.ceil(end_s / frame_s - 1e-9))
    return range(first, max(last, first + 1))


def _window(rows: list[FixRow], frame_s: float, start_s: float, end_s: float) -> dict[str, Any]:
    """Availability and error over the frames the window touches (``frames_touched``)."""
    touched = frames_touched(start_s, end_s, frame_s)
    inside = [r for r in rows if r.frame in touched]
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
    """Member slots lost in frames that no fault window of the run touches.

    The scenario's faults (jamming, a lost member, a link failure) drop beacons
    on purpose, the same in every run of one seed; a slot lost outside every
    window was lost by the host (a paced run that fell behind, a full socket
    buffer). Frames without any row are not counted here (see ``lost_slots``).
    """
    spans = [frames_touched(float(w["start_s"]), float(w["end_s"]), frame_s) for w in windows]
    lost = 0
    for r in rows:
        if not any(r.frame in touched for touched in spans):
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


def summarise_members(rows: list[MemberRow]) -> dict[str, dict[str, Any]]:
    """Each member's navigation, by sysid: frames, frames GNSS-denied, the horizontal
    RMS error with GNSS and without, the worst without, and the share of frames within
    the 3-sigma it stated (horizontal: 3 sqrt(2) sigma)."""
    out: dict[str, dict[str, Any]] = {}
    for sysid in sorted({r.sysid for r in rows}):
        mine = [r for r in rows if r.sysid == sysid]
        h = np.array([float(np.sqrt(r.err_e_m**2 + r.err_n_m**2)) for r in mine])
        off = np.array([r.gnss_denied for r in mine])
        sig = np.array([r.sigma_m for r in mine])

        def rms(x: np.ndarray) -> float | None:
            return float(np.sqrt(np.mean(x**2))) if x.size else None

        fix_h = np.array([float(np.sqrt(r.fix_err_e_m**2 + r.fix_err_n_m**2)) for r in mine])
        has_fix = np.isfinite(fix_h)
        fix_sig = np.array([r.fix_sigma_h_m for r in mine])
        out[str(sysid)] = {
            "frames": len(mine),
            "fixes": int(has_fix.sum()),
            "fix_error_h_rms_m": rms(fix_h[has_fix]),
            "fix_error_h_rms_denied_m": rms(fix_h[has_fix & off]),
            "fix_within_3sigma_h": (
                float(np.mean(fix_h[has_fix] <= 3.0 * fix_sig[has_fix])) if has_fix.any() else None
            ),
            "gnss_denied_frames": int(off.sum()),
            "error_h_rms_gnss_m": rms(h[~off]),
            "error_h_rms_denied_m": rms(h[off]),
            "error_h_max_denied_m": float(h[off].max()) if off.any() else None,
            "within_3sigma_h": float(np.mean(h <= 3.0 * np.sqrt(2.0) * sig)) if h.size else None,
        }
    return out


def write_summary(summary: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + "\n")
    log.info("wrote %s", path)
