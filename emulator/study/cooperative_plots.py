"""Plots of the cooperative study: every UAV's bound along the flight."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from emulator.study.cooperative_bounds import NetworkBounds
from emulator.study.figures import save_figure

__all__ = ["plot_network_bounds"]


def plot_network_bounds(b: NetworkBounds, path: Path) -> Path:
    """Horizontal 1-sigma of every UAV against time (log scale): the snapshot bound
    dashed, the motion bound solid; the spans a UAV has no GNSS shaded beneath."""
    fig, (ax, jam) = plt.subplots(
        2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [4, 1]}
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, sysid in enumerate(b.sysids):
        c = colours[i % len(colours)]
        snap = np.where(np.isfinite(b.snapshot_h_m[:, i]), b.snapshot_h_m[:, i], np.nan)
        ax.plot(b.t_s, snap, ls="--", lw=0.8, color=c)
        ax.plot(b.t_s, b.motion_h_m[:, i], lw=1.2, color=c, label=f"UAV {sysid}")
        jam.fill_between(b.t_s, i - 0.4, i + 0.4, where=b.denied[:, i], color=c, step="mid")
    ax.set_yscale("log")
    ax.set_ylabel("horizontal 1-sigma, m")
    ax.set_title("cooperative bound: snapshot (dashed), with the inertial model (solid)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(ncol=min(len(b.sysids), 5), fontsize=8)
    jam.set_yticks(range(len(b.sysids)), [str(s) for s in b.sysids])
    jam.set_ylabel("no GNSS")
    jam.set_xlabel("time, s")
    return save_figure(fig, path)
