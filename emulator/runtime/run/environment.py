"""What a run ran on: the versions of Python, the numerical stack and the BLAS in use.

Recorded with every run (the store's run table, summary.json) and printed by
``tsitl --version``, so two runs that differ can be told apart by what they
ran on. The BLAS is what threadpoolctl finds loaded (its library, version
and the kernel OpenBLAS picked for this CPU, which ``OPENBLAS_CORETYPE``
overrides); the model path does not go through it (emulator/truth/portable.py).
"""

from __future__ import annotations

import importlib.metadata
import platform

__all__ = ["PACKAGES", "blas", "versions"]

#: the packages whose versions a run records
PACKAGES = ("telemetric-sitl", "numpy", "scipy", "pymavlink", "pymap3d")


def _version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def blas() -> str:
    """The BLAS loaded for numpy: ``openblas 0.3.31 Haswell``, say."""
    import numpy  # noqa: F401 - loads the BLAS that threadpoolctl then finds
    from threadpoolctl import threadpool_info

    libs = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    if not libs:
        return "none found"
    # numpy's own, wherever it is listed: scipy brings another, loaded first once scipy
    # is imported (then a process that imported scipy would report scipy's)
    mine = [i for i in libs if "numpy" in str(i.get("filepath", ""))]
    lib = (mine or libs)[0]
    parts = [str(lib.get("internal_api", "?")), str(lib.get("version", "?"))]
    if lib.get("architecture"):
        parts.append(str(lib["architecture"]))
    return " ".join(parts)


def versions() -> dict[str, str]:
    """Python, each of :data:`PACKAGES` and the BLAS, by name."""
    out = {"python": platform.python_version()}
    out.update({name: _version(name) for name in PACKAGES})
    out["blas"] = blas()
    return out
