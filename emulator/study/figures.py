"""One way to write a study's figure: laid out, its folder made, saved, closed, logged."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

__all__ = ["save_figure"]

log = logging.getLogger(__name__)


def save_figure(fig: Figure, path: Path | str) -> Path:
    """Save ``fig`` as ``path`` (PNG at 110 dpi) and close it; the path written."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    log.info("wrote %s", p)
    return p
