"""Plot of the geometry study: each configuration's bound along the flight."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from emulator.study.figures import save_figure

__all__ = ["plot_bounds"]

log = logging.getLogger(__name__)


def plot_bounds(
    t_s: NDArray[np.float64], bounds: dict[str, NDArray[np.float64]], k_m: float, path: Path
) -> Path:
    """East, north and up 1-sigma bound (log scale) against time, one line per configuration."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for name, sigma in bounds.items():
        for i, ax in enumerate(axes):
            ax.plot(t_s, sigma[:, i], lw=1.0, label=name)
    for ax, axis in zip(axes, ("east", "north", "up"), strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(f"{axis} 1-sigma, m")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_title(f"Cramér-Rao bound of the leader's position, range error {k_m:g} m (1-sigma)")
    axes[0].legend(fontsize=8, ncol=2)
    axes[-1].set_xlabel("t, s")
    return save_figure(fig, path)
