"""Truth plots: the formation's tracks, like the paper's Figure 3."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from emulator.study.figures import save_figure
from emulator.truth.tracks import local_en
from emulator.truth.trajectory import FlightTruth

__all__ = ["plot_tracks"]

log = logging.getLogger(__name__)


def plot_tracks(truth: FlightTruth, names: list[str], path: str | Path) -> None:
    """Tracks in a local east/north frame: the whole flight and the turns."""
    en = local_en(truth)
    fig, (ax_all, ax_turn) = plt.subplots(1, 2, figsize=(13, 5.5), width_ratios=[1.6, 1])
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    turns = truth.segment > 0
    straight_end = int(np.argmax(turns)) - 1 if np.any(turns) else len(truth.t_s) - 1
    for i, name in enumerate(names):
        c = colors[i % len(colors)]
        for ax in (ax_all, ax_turn):
            ax.plot(en[:, i, 0], en[:, i, 1], color=c, lw=1.2 if i == 0 else 0.8, label=name)
        ax_all.plot(*en[0, i], "+", color=c, ms=10, mew=2)
        ax_all.plot(*en[straight_end, i], "+", color="k", ms=8)
        ax_turn.plot(*en[straight_end, i], "*", color=c, ms=9)
        ax_turn.plot(*en[-1, i], "o", color=c, ms=6, mfc="none")
    ax_all.set_title("Formation flight (+ start, black + end of the straight leg)")
    ax_turn.set_title("The turns (* start, o end)")
    for ax in (ax_all, ax_turn):
        ax.set_xlabel("east, km")
        ax.set_ylabel("north, km")
        ax.grid(True, alpha=0.3)
    ax_all.legend(loc="lower left", fontsize=8)
    ax_turn.set_aspect("equal", adjustable="box")
    if np.any(turns):
        sel = en[turns]
        pad = 0.5
        ax_turn.set_xlim(sel[..., 0].min() - pad, sel[..., 0].max() + pad)
        ax_turn.set_ylim(sel[..., 1].min() - pad, sel[..., 1].max() + pad)
    save_figure(fig, path)
