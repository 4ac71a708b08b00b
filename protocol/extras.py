"""The optional extras: what each needs, and one error naming the one missing.

``make demo`` installs the core only (numpy, scipy, pymavlink, matplotlib, rich);
the live view, the factor-graph smoother, campaigns and the GCS tools are extras
of pyproject.toml, installed by ``make test`` or ``pip install 'telemetric-sitl[X]'``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRAS", "MissingExtraError", "require"]

#: extra (pyproject.toml's optional-dependencies) -> what needs it
EXTRAS: dict[str, str] = {
    "view": "the live view and `tsitl export --format rrd|mcap`",
    "coop": "the factor-graph smoother (coop_smoother)",
    "campaign": "`tsitl campaign` (Dask and its Parquet table)",
    "gcs": "`tsitl up --mavproxy` and the GCS tests",
}


class MissingExtraError(ImportError):
    """An optional extra is not installed; the message says which and how to install it."""


def require(module: str, extra: str) -> ModuleType:
    """``module``, imported; or :class:`MissingExtraError` naming ``extra`` and its install line."""
    purpose = EXTRAS[extra]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{purpose} needs {module.split('.', maxsplit=1)[0]}, which is not installed: "
            f"pip install 'telemetric-sitl[{extra}]' (or make test, which installs every extra)"
        ) from exc
