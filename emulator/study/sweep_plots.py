"""Plots of the error study, analogous to the paper's Figures 9-19."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from emulator.study.figures import save_figure
from emulator.study.sweep import SweepRow, SweepTrace

__all__ = ["plot_against_k", "plot_trace"]

log = logging.getLogger(__name__)


#: the signed mean m_x is drawn linear within this of zero, m
MEAN_LINEAR_M = 1e-3
#: the position panels switch from a linear axis (in um or mm) to symlog above this, m
SYMLOG_FROM_M = 1e-2
UM_BELOW_M = 1e-4


#: below this availability a point's error is greyed out (over too few fixes to compare)
AVAILABLE_FROM = 0.9


def _save(fig: Figure, path: Path) -> Path:
    return save_figure(fig, path)


def plot_trace(traces: Sequence[SweepTrace], names: Sequence[str], out_dir: Path) -> list[Path]:
    """For one k: range errors (Figures 9, 12, 14) and fix errors (10, 11, 13, 15)."""
    k = traces[0].k
    tag = f"{k:g}".replace(".", "p")
    paths = []
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, name in enumerate(names):
        ax.plot(traces[0].t_s, traces[0].range_error_m[:, i], lw=1, label=name)
    ax.set_title(f"Distance measurement errors, eq. (43), k = {k:g} (first draw)")
    ax.set_xlabel("t, s")
    ax.set_ylabel("Δd, m")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out_dir / f"range_errors_k{tag}.png"))

    fig, axes = plt.subplots(len(traces), 1, figsize=(9, 2.8 * len(traces)), squeeze=False)
    for ax, tr in zip(axes[:, 0], traces, strict=True):
        t = tr.t_s
        # an epoch without a usable fix is a gap (NaN breaks the line), never joined
        ok = np.ones(len(t), dtype=bool) if tr.usable is None else tr.usable
        enu = np.where(ok[:, None], tr.error_enu_m, np.nan)
        for j, lab in enumerate(("east", "north", "up")):
            ax.plot(t, enu[:, j], lw=0.8, label=lab)
        norm = np.where(ok, np.linalg.norm(tr.error_ecef_m, axis=-1), np.nan)
        ax.plot(t, norm, color="red", lw=1.2, label="|error|")
        left = "" if ok.all() else f"; {1.0 - ok.mean():.0%} of epochs without a usable fix: gaps"
        ax.set_title(f"{tr.method}: fix error, k = {k:g} (first draw{left})")
        top = float(np.nanmax(norm)) if np.isfinite(norm).any() else 0.0
        if top < SYMLOG_FROM_M:  # small errors: a linear axis in a unit that reads plainly
            scale, unit = (1e6, "µm") if top < UM_BELOW_M else (1e3, "mm")
            for line in ax.get_lines():
                line.set_ydata(np.asarray(line.get_ydata()) * scale)
            ax.relim()
            ax.autoscale_view()
            ax.set_ylabel(unit)
        else:
            ax.set_ylabel("m")
            ax.set_yscale("symlog", linthresh=SYMLOG_FROM_M)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("t, s")
    paths.append(_save(fig, out_dir / f"position_errors_k{tag}.png"))
    return paths


def plot_against_k(rows: Sequence[SweepRow], out_dir: Path) -> Path:
    """m_x, sigma_x^2, m_p and sigma_p^2 against k (Figures 16-19), and below them each
    method's availability: a point whose availability is under :data:`AVAILABLE_FROM`
    is drawn hollow and grey in the error panels (its error is over few fixes)."""
    fig = plt.figure(figsize=(11, 10.5))
    grid = fig.add_gridspec(3, 2, height_ratios=(1, 1, 0.6))
    axes = [fig.add_subplot(grid[i // 2, i % 2]) for i in range(4)]
    ax_av = fig.add_subplot(grid[2, :])
    panels = [
        ("mean_x_m", "m_x, m (Fig. 16)", False),
        ("var_x_m2", "σ_x², m² (Fig. 17)", True),
        ("error_mean_m", "m_p, m (Fig. 18)", True),
        ("error_var_m2", "σ_p², m² (Fig. 19)", True),
    ]
    methods = list(dict.fromkeys(r.method for r in rows))
    positive = [r.k for r in rows if r.k > 0]
    # k = 0 (exact data) is a point too: a symmetric-log axis, linear below the least k
    k_lin = min(positive) / 2.0 if positive else 1.0
    greyed = False
    for ax, (field, label, log_y) in zip(axes, panels, strict=True):
        for m in methods:
            sel = [r for r in rows if r.method == m]
            ks = np.array([r.k for r in sel])
            vals = np.array([getattr(r, field) for r in sel])
            low = np.array([r.availability < AVAILABLE_FROM for r in sel])
            (line,) = ax.plot(ks, vals, "-", label=m)
            ax.plot(ks[~low], vals[~low], "o", color=line.get_color())
            if low.any():
                greyed = True
                ax.plot(ks[low], vals[low], "o", mfc="white", mec="0.6", color="0.6")
        ax.set_xscale("symlog", linthresh=k_lin)
        if log_y:  # positive even for exact data (rounding): a log axis holds k = 0 too
            ax.set_yscale("log")
        else:  # a signed mean: linear within a millimetre of zero
            ax.set_yscale("symlog", linthresh=MEAN_LINEAR_M)
        ax.set_xlabel("k, m (navigation error, 1-sigma per axis; 0: exact data)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    for m in methods:
        sel = [r for r in rows if r.method == m]
        ax_av.plot([r.k for r in sel], [r.availability for r in sel], "o-", label=m)
    ax_av.axhline(AVAILABLE_FROM, color="0.5", ls="--", lw=0.8)
    ax_av.set_xscale("symlog", linthresh=k_lin)
    ax_av.set_ylim(-0.03, 1.03)
    ax_av.set_ylabel("availability")
    ax_av.set_xlabel("k, m")
    ax_av.grid(True, which="both", alpha=0.3)
    ax_av.legend(fontsize=8, ncol=len(methods))
    note = f" (hollow grey: availability under {AVAILABLE_FROM:g})" if greyed else ""
    fig.suptitle("Fix error against the navigation error constant k" + note)
    return _save(fig, out_dir / "errors_vs_k.png")
