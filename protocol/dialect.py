"""The telemetric MAVLink dialect, generated with pymavlink's mavgen when first loaded.

``protocol/telemetric.xml`` includes common.xml. Its Python module is
generated into a cache directory keyed by a hash of the XML files and the
pymavlink version, so it is rebuilt whenever either changes and never edited
by hand. Concurrent processes (five UAVs starting at once) serialise the
generation with a lock file and publish it with an atomic rename.

Nothing generates it as a side effect: a process calls :func:`load_dialect`
once, explicitly, and hands the module to its codec (``Encoder``,
``Decoder``). The cache is ``$TSITL_CACHE_DIR`` or ``$XDG_CACHE_HOME/telemetric-sitl``
(default ``~/.cache/telemetric-sitl``).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib.util
import logging
import os
import py_compile
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

__all__ = [
    "DIALECT_XML",
    "INSTALLED_NAME",
    "Dialect",
    "cache_dir",
    "dialect_module_path",
    "generate",
    "install",
    "installed",
    "load_dialect",
    "uninstall",
]

log = logging.getLogger(__name__)

DIALECT_XML = Path(__file__).resolve().parent / "telemetric.xml"
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
_MODULE = "telemetric_mavlink"
#: The name other tools know it by once installed: ``pymavlink.dialects.v20.telemetric``,
#: ``mavlogdump.py --dialect telemetric``, ``mavproxy.py --dialect telemetric``.
INSTALLED_NAME = "telemetric"


def _definitions_dir() -> Path:
    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def cache_dir() -> Path:
    env = os.environ.get("TSITL_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "telemetric-sitl"


def _key() -> str:
    h = hashlib.sha256()
    h.update(DIALECT_XML.read_bytes())
    for name in _INCLUDES:
        h.update((_definitions_dir() / name).read_bytes())
    h.update(getattr(pymavlink, "__version__", "?").encode())
    h.update(Path(mavgen.__file__).read_bytes())
    return h.hexdigest()[:16]


def generate(out_dir: Path) -> Path:
    """Run mavgen on the dialect into ``out_dir``; returns the module path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        work = Path(tmp)
        shutil.copy(DIALECT_XML, work / "telemetric.xml")
        for name in _INCLUDES:
            shutil.copy(_definitions_dir() / name, work / name)
        target = work / f"{_MODULE}.py"
        opts = mavgen.Opts(str(target), wire_protocol="2.0", language="Python3", validate=True)
        # mavgen prints its progress; keep it out of our output
        with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
            ok = mavgen.mavgen(opts, [str(work / "telemetric.xml")])
        if not ok or not target.exists():
            raise RuntimeError(f"mavgen failed to generate the dialect from {DIALECT_XML}")
        final = out_dir / f"{_MODULE}.py"
        os.replace(target, final)
    log.info("generated the MAVLink dialect into %s", final)
    return final


def dialect_module_path() -> Path:
    """The generated module, made if missing, with its bytecode beside it.

    The module is 1.8 MB of Python: compiling it costs every process about
    0.6 s of CPU. Its bytecode is written once, explicitly (py_compile writes
    even where PYTHONDONTWRITEBYTECODE is set, and the import then reads it).
    """
    out = cache_dir() / f"mavlink-{_key()}"
    path = out / f"{_MODULE}.py"
    pyc = Path(importlib.util.cache_from_source(str(path)))
    if path.exists() and pyc.exists():
        return path
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            generate(out)
        if not pyc.exists():
            py_compile.compile(str(path), cfile=str(pyc), doraise=True)
    return path


#: The generated module: pymavlink's ``MAVLink`` class and its message classes.
Dialect = ModuleType


def load_dialect() -> Dialect:
    """Generate the dialect if its cache is stale, import it, return the module.

    Call once per process and pass the module on; loading again returns the
    module already imported.
    """
    path = dialect_module_path()
    loaded = sys.modules.get(_MODULE)
    if loaded is not None and getattr(loaded, "__file__", None) == str(path):
        return loaded
    spec = importlib.util.spec_from_file_location(_MODULE, path)
    if spec is None or spec.loader is None:  # pragma: no cover - file just checked
        raise ImportError(f"cannot load the generated dialect at {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[_MODULE] = module
    spec.loader.exec_module(module)
    return module


def _targets(target_dir: Path | None) -> list[Path]:
    """Where :func:`install` writes: pymavlink's ``dialects/v20`` and ``dialects/v10``.

    mavutil looks in ``v10`` unless ``MAVLINK20`` is set in the environment; the
    MAVLink 2 module decodes MAVLink 1 frames as well, so one module serves both.
    """
    if target_dir is not None:
        return [target_dir]
    v20 = _definitions_dir()
    return [v20, v20.parent / "v10"]


def installed(target_dir: Path | None = None) -> bool:
    """Whether :func:`install` put this very dialect into pymavlink's dialect folders."""
    module = dialect_module_path().read_bytes()
    for d in _targets(target_dir):
        py = d / f"{INSTALLED_NAME}.py"
        if not (py.exists() and py.read_bytes() == module):
            return False
    return True


def install(target_dir: Path | None = None) -> list[Path]:
    """Put the dialect where pymavlink's tools look for it (explicit: ``tsitl dialect --install``).

    Writes ``telemetric.py`` (the generated module) and ``telemetric.xml`` into
    pymavlink's ``dialects/v20`` and ``v10`` (or ``target_dir``), so that
    ``mavutil`` (``dialect="telemetric"``), ``mavlogdump.py --dialect telemetric``
    and MAVProxy's ``--dialect telemetric`` decode RANGING_BEACON, SIM_TRUTH and
    TELEMETRIC_FIX by name. Each file is replaced atomically; the paths written.
    """
    written = []
    for d in _targets(target_dir):
        for src, name in (
            (dialect_module_path(), f"{INSTALLED_NAME}.py"),
            (DIALECT_XML, f"{INSTALLED_NAME}.xml"),
        ):
            with tempfile.NamedTemporaryFile(dir=d, delete=False, suffix=".tmp") as tmp:
                tmp.write(src.read_bytes())
            os.replace(tmp.name, d / name)
            written.append(d / name)
        log.info("installed the MAVLink dialect into %s", d)
    return written


def uninstall(target_dir: Path | None = None) -> list[Path]:
    """Remove what :func:`install` wrote; the paths removed."""
    removed = []
    for d in _targets(target_dir):
        for name in (f"{INSTALLED_NAME}.py", f"{INSTALLED_NAME}.xml"):
            if (d / name).exists():
                (d / name).unlink()
                removed.append(d / name)
    return removed
