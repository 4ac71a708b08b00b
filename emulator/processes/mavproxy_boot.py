"""Run MAVProxy with the telemetric dialect loaded from a file, not installed.

``python mavproxy_boot.py DIALECT.py MAVPROXY.py [MAVProxy's arguments]``: the
generated dialect module (protocol/dialect.py makes it) is loaded under the
name pymavlink looks for, ``pymavlink.dialects.v20.telemetric``, and then
MAVProxy's own script runs as if started by itself. Only the standard library
and pymavlink are used here, so it runs under the Python of a MAVProxy in any
other environment (its own virtual environment, say) that has pymavlink.
"""

from __future__ import annotations

import importlib.util
import os
import runpy
import sys

NAME = "telemetric"


def main(argv: list[str]) -> None:
    if len(argv) < 2:  # noqa: PLR2004 - the two paths
        raise SystemExit("usage: mavproxy_boot.py DIALECT.py MAVPROXY.py [ARGS...]")
    dialect, script, *args = argv
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects import v20

    full = f"pymavlink.dialects.v20.{NAME}"
    spec = importlib.util.spec_from_file_location(full, dialect)
    if spec is None or spec.loader is None:
        raise SystemExit(f"mavproxy_boot: cannot load the dialect {dialect}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[full] = module
    spec.loader.exec_module(module)
    setattr(v20, NAME, module)
    print(f"tsitl: MAVProxy with the {NAME} dialect from {dialect}", flush=True)
    sys.argv = [script, *args]
    runpy.run_path(script, run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
