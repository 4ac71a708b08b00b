"""`tsitl up --mavproxy`: MAVProxy on the run's GCS output, the way sim_vehicle.py starts it.

MAVProxy is found beside this Python (the same environment) or on PATH (its
own); it runs under its own interpreter (its script's first line) through
mavproxy_boot.py, which loads the project's dialect from the generated file:
nothing is installed into MAVProxy's environment. It listens where the ground
sends the GCS stream, records RUN_DIR/mavproxy.tlog, keeps its state in
RUN_DIR/mavproxy, and gets the run's signing key (a signed run's commands
need it).
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from protocol.dialect import dialect_module_path
from protocol.ports import Address

__all__ = ["BOOT", "MavProxyLaunch", "find_mavproxy"]

BOOT = Path(__file__).with_name("mavproxy_boot.py")


def find_mavproxy() -> Path | None:
    """mavproxy.py beside this interpreter, else on PATH; None if neither."""
    here = Path(sys.executable).with_name("mavproxy.py")
    if here.is_file():
        return here
    found = shutil.which("mavproxy.py")
    return Path(found) if found else None


def _interpreter(script: Path) -> str:
    """The Python a script's first line names (``#!/path/python``), else this one."""
    with script.open("rb") as f:
        first = f.readline().decode(errors="replace").strip()
    if first.startswith("#!"):
        words = first[2:].split()
        if words and Path(words[0]).name == "env" and len(words) > 1:
            return shutil.which(words[1]) or sys.executable
        if words and Path(words[0]).exists():
            return words[0]
    return sys.executable


@dataclass(frozen=True)
class MavProxyLaunch:
    """How MAVProxy is started for a run."""

    script: Path
    master: Address
    run_dir: Path
    key_hex: str | None = None
    console: bool = False
    map: bool = False

    @property
    def tlog(self) -> Path:
        """Where MAVProxy records the run (absolute)."""
        return self.run_dir.resolve() / "mavproxy.tlog"

    def command(self) -> list[str]:
        host, port = self.master
        cmd = [_interpreter(self.script), str(BOOT), str(dialect_module_path()), str(self.script)]
        cmd += ["--master", f"udpin:{host}:{port}", "--dialect", "telemetric"]
        cmd += ["--source-system", "255", "--nowait"]
        # absolute: MAVProxy runs in the run directory and puts a relative --logfile
        # under its --state-basedir (runs/X/runs/X/mavproxy/runs/X/mavproxy.tlog)
        cmd += ["--logfile", str(self.tlog)]
        cmd += ["--state-basedir", str(self.run_dir.resolve() / "mavproxy")]
        init = ["set flushlogs 1"]
        if self.key_hex is not None:
            init.append(f"signing key {self.key_hex}")  # MAVProxy loads its signing module
        cmd += ["--cmd", "; ".join(init)]
        if self.console:
            cmd.append("--console")
        if self.map:
            cmd.append("--map")
        return cmd
