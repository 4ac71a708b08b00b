"""A run's figures from its rows: error.png, consistency.png, tracks.png.

Every figure draws every frame of the run: a frame without a fix is a gap
(NaN breaks the line) inside a grey band named in the legend, never a line
drawn across it. Each axis has one unit, and its notes use it too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emulator.truth.geodesy import ecef2geodetic, ecef2local_en
from ground.core.monitor import FixRow, MemberRow

__all__ = ["along_cross", "gaps", "plot_members", "plot_run", "units"]

F64 = NDArray[np.float64]

log = logging.getLogger(__name__)

#: axes are clipped at this quantile of |error| times the margin (the start-up and
#: rare outliers beyond it are marked at the edge)
CLIP_QUANTILE = 0.99
CLIP_MARGIN = 1.5
#: errors below these are drawn in micrometres, millimetres
UM_BELOW_M = 1e-4
MM_BELOW_M = 0.1
#: a log axis does not go below this (an exact fix's error is 0)
LOG_FLOOR_M = 1e-9
GAP_COLOUR = "0.85"


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend, imported when a plot is drawn: at the
    top it cost every UAV process 0.3 s of start-up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt: Any, fig: Any, path: Path, note: str = "") -> Path:
    """Write ``fig``; ``note`` (what the members' error was) heads it in small grey."""
    if note:
        fig.suptitle(f"members' navigation error: {note}", fontsize=9, color="0.35")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def units(limit_m: float) -> tuple[float, str]:
    """The scale and unit that make an axis of +-``limit_m`` read in plain numbers."""
    if limit_m < UM_BELOW_M:
        return 1e6, "µm"
    if limit_m < MM_BELOW_M:
        return 1e3, "mm"
    return 1.0, "m"


def gaps(t_s: F64, available: NDArray[np.bool_], frame_s: float) -> list[tuple[float, float]]:
    """The spans of sim time (start, end) of consecutive frames without a fix."""
    bad = ~available
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    half = frame_s / 2.0
    return [
        (float(t_s[a]) - half, float(t_s[b - 1]) + half)
        for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]


def along_cross(truth_en: F64, err_en: F64) -> tuple[F64, F64]:
    """Along-track and cross-track (to the right) error from east/north truth and error:
    the track's direction from the truth's central differences."""
    d = np.gradient(truth_en, axis=0)
    norm = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    u = d / np.where(norm > 0.0, norm, 1.0)[:, None]
    along = err_en[:, 0] * u[:, 0] + err_en[:, 1] * u[:, 1]
    cross = err_en[:, 0] * u[:, 1] - err_en[:, 1] * u[:, 0]
    return along, cross


def _frame_s(t: F64) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.1


def _shade(ax: Any, spans: list[tuple[float, float]], label: bool) -> None:
    for i, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color=GAP_COLOUR, lw=0, label="no fix" if label and i == 0 else None)


def _column(rows: Sequence[FixRow], name: str) -> F64:
    """A field of every row, NaN where the frame has no fix."""
    v = np.array([getattr(r, name) for r in rows], dtype=float)
    ok = np.array([r.available for r in rows], dtype=bool)
    return np.where(ok, v, np.nan)


def _clipped(ax: Any, t: F64, v: F64, limit: float, scale: float, colour: str) -> int:
    """``v`` clipped at +-limit, the values beyond marked at the edge; how many."""
    ax.plot(t, np.clip(v, -limit, limit) * scale, lw=0.8, color=colour)
    with np.errstate(invalid="ignore"):
        out = np.abs(v) > limit
    if np.any(out):
        ax.plot(t[out], np.sign(v[out]) * limit * scale, "^", ms=3, color=colour)
    return int(out.sum())


def _plot_error(rows: Sequence[FixRow], path: Path, note: str = "") -> Path:
    """East, north and up error, each on its own axis clipped at its steady level."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    t = np.array([r.t_s for r in rows])
    ok = np.array([r.available for r in rows], dtype=bool)
    spans = gaps(t, ok, _frame_s(t)) if len(t) else []
    parts = [("err_e_m", "east", "tab:blue"), ("err_n_m", "north", "tab:orange")]
    parts.append(("err_u_m", "up", "tab:green"))
    for ax, (name, label, colour) in zip(axes, parts, strict=True):
        v = _column(rows, name)
        finite = np.abs(v[np.isfinite(v)])
        limit = float(np.quantile(finite, CLIP_QUANTILE)) * CLIP_MARGIN if finite.size else 0.0
        limit = limit or 1e-9
        scale, unit = units(limit)
        _shade(ax, spans, label=ax is axes[0])
        beyond = _clipped(ax, t, v, limit, scale, colour) if len(t) else 0
        ax.set_ylim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax.set_ylabel(f"{label} error, {unit}")
        ax.grid(True, alpha=0.3)
        if beyond:
            ax.text(
                0.01, 0.95, f"clipped at ±{limit * scale:.3g} {unit}: {beyond} beyond (triangles)",
                transform=ax.transAxes, va="top", fontsize=8,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"},
            )  # fmt: skip
    if spans:
        axes[0].legend(fontsize=8, loc="upper right")
    fixes, frames = int(ok.sum()), len(rows)
    axes[0].set_title(
        f"Telemetric fix error of the leader: {fixes} fixes in {frames} frames\n"
        "(the paper's Figure 10 is k = 0: its method's own error, 0.044 m mean; Figure 13, k = 0.5)"
    )
    axes[-1].set_xlabel("t, s")
    return _save(plt, fig, path, note)


def _plot_consistency(rows: Sequence[FixRow], path: Path, note: str = "") -> Path:
    """Horizontal and vertical error against the fix's own 1- and 3-sigma, on a log axis
    (the start-up's sigma is orders of magnitude above the steady state's)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    t = np.array([r.t_s for r in rows])
    ok = np.array([r.available for r in rows], dtype=bool)
    spans = gaps(t, ok, _frame_s(t)) if len(t) else []
    e, n = _column(rows, "err_e_m"), _column(rows, "err_n_m")
    parts = (
        (np.sqrt(e * e + n * n), _column(rows, "sigma_h_m"), "horizontal"),
        (np.abs(_column(rows, "err_u_m")), _column(rows, "sigma_v_m"), "vertical"),
    )
    for ax, (err, sigma, label) in zip(axes, parts, strict=True):
        _shade(ax, spans, label=True)
        shown = np.where(np.isfinite(sigma), sigma, np.nan)
        ax.fill_between(t, shown, 3.0 * shown, color="tab:blue", alpha=0.15, label="1 to 3 sigma")
        ax.plot(t, shown, color="tab:blue", lw=0.8, label="1 sigma")
        ax.plot(t, np.maximum(err, LOG_FLOOR_M), ".", color="tab:red", ms=1.5, label="|error|")
        low = np.concatenate([err[err > 0], shown[shown > 0]])
        if low.size:  # the axis starts a little below the smallest value drawn
            ax.set_ylim(bottom=max(float(np.nanmin(low)) / 3.0, LOG_FLOOR_M))
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(err) & np.isfinite(sigma)
            within = float(np.mean(err[inside] <= 3.0 * sigma[inside])) if inside.any() else 0.0
        ax.set_yscale("log")
        ax.set_ylabel(f"{label}, m (log)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right", ncol=4)
        ax.text(
            0.01, 0.05, f"{within:.1%} of the fixes within 3 sigma",
            transform=ax.transAxes, fontsize=8,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"},
        )  # fmt: skip
    axes[0].set_title("The fix against its own covariance (the estimator's 1 and 3 sigma)")
    axes[-1].set_xlabel("t, s")
    return _save(plt, fig, path, note)


def _plot_tracks(rows: Sequence[FixRow], path: Path, note: str = "") -> Path:
    """Where fix and truth differ: along- and cross-track error over time, the track
    with the frames without a fix in red, and the fix minus truth from above."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 7))
    grid = fig.add_gridspec(2, 2, width_ratios=(3, 2), height_ratios=(1, 1))
    ax_t = fig.add_subplot(grid[0, :])
    ax_map = fig.add_subplot(grid[1, 0])
    ax_err = fig.add_subplot(grid[1, 1])
    if rows:
        t = np.array([r.t_s for r in rows])
        ok = np.array([r.available for r in rows], dtype=bool)
        truth = np.array([(r.true_x_m, r.true_y_m, r.true_z_m) for r in rows])
        origin = ecef2geodetic(truth[0])
        en_truth = ecef2local_en(truth, *origin)
        err_en = np.stack([_column(rows, "err_e_m"), _column(rows, "err_n_m")], axis=-1)
        along, cross = along_cross(en_truth, err_en)
        both = np.abs(np.concatenate([along, cross]))
        both = both[np.isfinite(both)]
        limit = float(np.quantile(both, CLIP_QUANTILE)) * CLIP_MARGIN if both.size else 0.0
        limit = limit or 1e-9
        scale, unit = units(limit)
        _shade(ax_t, gaps(t, ok, _frame_s(t)), label=True)
        ax_t.plot(t, np.clip(along, -limit, limit) * scale, lw=0.8, label="along-track")
        ax_t.plot(
            t,
            np.clip(cross, -limit, limit) * scale,
            lw=0.8,
            label="cross-track (+ right of the track)",
        )
        ax_t.set_ylim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax_t.set_ylabel(f"error, {unit}")
        ax_t.set_xlabel("t, s")
        ax_t.legend(fontsize=8, loc="upper right", ncol=3)
        ax_t.set_title("Leader: fix minus truth along and across its track")
        _track_map(ax_map, en_truth / 1e3, ok)
        en_ok = err_en[ok]
        if en_ok.size:
            sc = ax_err.scatter(
                *(np.clip(en_ok, -limit, limit) * scale).T, c=t[ok], s=3, cmap="viridis"
            )
            fig.colorbar(sc, ax=ax_err, label="t, s")
        ax_err.set_xlim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax_err.set_ylim(-1.05 * limit * scale, 1.05 * limit * scale)
        ax_err.set_aspect("equal")
        ax_err.locator_params(axis="x", nbins=4)  # its labels side by side must not touch
        ax_err.set_xlabel(f"east error, {unit}")
        ax_err.set_ylabel(f"north error, {unit}")
        ax_err.set_title("fix minus truth, from above")
    for a in (ax_t, ax_map, ax_err):
        a.grid(True, alpha=0.3)
    return _save(plt, fig, path, note)


def _track_map(ax: Any, km: F64, ok: NDArray[np.bool_]) -> None:
    """The track from above (km), the frames without a fix in red."""
    ax.plot(km[:, 0], km[:, 1], "-", lw=2, color="0.6", label="truth")
    if (~ok).any():
        ax.plot(km[~ok, 0], km[~ok, 1], ".", ms=3, color="tab:red", label="no fix")
    ax.plot(km[0, 0], km[0, 1], "o", color="k", ms=4, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east, km")
    ax.set_ylabel("north, km")
    ax.set_title("the track")
    ax.legend(fontsize=8)


def plot_run(rows: list[FixRow], out_dir: Path, members_error: str = "") -> list[Path]:
    """error.png, tracks.png and consistency.png of a run's rows (every frame);
    ``members_error`` (the members' navigation error in words) under each title."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        _plot_error(rows, out_dir / "error.png", members_error),
        _plot_tracks(rows, out_dir / "tracks.png", members_error),
        _plot_consistency(rows, out_dir / "consistency.png", members_error),
    ]


def plot_members(rows: Sequence[MemberRow], run_dir: Path) -> Path | None:
    """members.png: every member's horizontal navigation error against time, with the
    3-sigma it stated (horizontal: 3 sqrt(2) sigma), its GNSS-denied spans shaded;
    None when the run has no member rows."""
    sysids = sorted({r.sysid for r in rows})
    if not sysids:
        return None
    if not any(math.isfinite(r.fix_err_e_m) or r.err_e_m or r.err_n_m for r in rows):
        log.info("members.png: every member reported its true position, nothing to draw")
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(len(sysids), 1, figsize=(10, 1.9 * len(sysids) + 0.8),
                             sharex=True, squeeze=False)  # fmt: skip
    for ax, sysid in zip(axes[:, 0], sysids, strict=True):
        mine = [r for r in rows if r.sysid == sysid]
        t = np.array([r.t_s for r in mine])
        h = np.array([float(np.sqrt(r.err_e_m**2 + r.err_n_m**2)) for r in mine])
        three = 3.0 * np.sqrt(2.0) * np.array([r.sigma_m for r in mine])
        off = np.array([r.gnss_denied for r in mine])
        top = max(float(max(np.nanmax(three), np.nanmax(h))) * 1.1, 1e-3)
        if off.any():
            ax.fill_between(t, 0.0, top, where=off, color=GAP_COLOUR, step="mid")
        ax.plot(t, h, lw=0.8, label="reported position's horizontal error")
        ax.plot(t, three, lw=0.8, ls="--", color="C3", label="3-sigma it stated")
        fix = np.array([float(np.sqrt(r.fix_err_e_m**2 + r.fix_err_n_m**2)) for r in mine])
        if np.isfinite(fix).any():  # cooperative: its own fix, also when it has GNSS
            ax.plot(t, fix, lw=0.8, color="C2", label="its cooperative fix's")
            top = max(top, float(np.nanmax(fix)) * 1.1)
        ax.set_ylim(0.0, top)
        ax.set_ylabel(f"UAV {sysid}, m")
        ax.grid(True, alpha=0.3)
    from matplotlib.patches import Patch

    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles.append(Patch(color=GAP_COLOUR))
    labels.append("GNSS denied: its own solution")
    axes[0, 0].legend(handles, labels, loc="upper left", fontsize=8, ncol=4)
    axes[0, 0].set_title("the members' reported positions against truth")
    axes[-1, 0].set_xlabel("time, s")
    return _save(plt, fig, run_dir / "members.png")
