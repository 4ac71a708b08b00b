"""Plot of the navigation study: each configuration's error against k, with its bound."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from emulator.study.figures import save_figure
from emulator.study.navigation_score import NavRow

__all__ = ["plot_configurations"]

log = logging.getLogger(__name__)


def plot_configurations(rows: Sequence[NavRow], path: Path) -> Path:
    """Horizontal RMS (solid) and its snapshot bound (dotted) against k, one panel per model."""
    models = sorted({r.model for r in rows})
    fig, axes = plt.subplots(1, len(models), figsize=(6 * len(models), 5), squeeze=False)
    for ax, model in zip(axes[0], models, strict=True):
        names = list(dict.fromkeys(r.configuration for r in rows))
        for i, name in enumerate(names):
            mine = sorted(
                (r for r in rows if r.model == model and r.configuration == name), key=lambda r: r.k
            )
            if not mine:
                continue
            ks = [r.k for r in mine]
            colour = f"C{i}"
            ax.plot(ks, [r.rms_h_m for r in mine], "o-", color=colour, label=name)
            ax.plot(ks, [r.bound_h_m for r in mine], ":", color=colour)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("k, m (members' navigation error, 1-sigma per axis)")
        ax.set_ylabel("horizontal RMS error, m (dotted: snapshot bound)")
        ax.set_title(f"error model {model}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    return save_figure(fig, path)
