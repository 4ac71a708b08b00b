"""`tsitl view RUN_DIR` and `tsitl export RUN_DIR --format ...`."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["cmd_export", "cmd_view"]


def cmd_view(args: argparse.Namespace) -> int:
    from emulator.runtime.lifetime import Interrupted, signals_interrupt
    from emulator.view.show import finished_run
    from emulator.view.viewer import ViewServer
    from ground.outputs.rerun_view import RerunView

    run = finished_run(args.run_dir)
    if not run.rows:
        raise ValueError(f"{run.run_dir}: the run has no rows to show")
    try:
        server = ViewServer.start(run.run_dir / "view", web_port=args.port)
    except (ImportError, RuntimeError) as exc:
        raise ValueError(f"tsitl view: {exc}") from exc
    with server:
        view = RerunView.connect(server.url, run.scene.sysids, recording_id=run.recording_id)
        for batch in run.batches():
            view.send(batch)
        view.close()
        print(f"tsitl view: {run.run_dir}, {len(run.rows)} frames, at {server.page}", flush=True)
        if args.for_s is not None:
            time.sleep(args.for_s)
            return 0
        print("Ctrl-C to close the view", flush=True)
        with signals_interrupt():
            try:
                while server.process.poll() is None:
                    time.sleep(0.2)
            except (KeyboardInterrupt, Interrupted):
                print("tsitl view: closed", file=sys.stderr)
                return 0
    print(f"tsitl view: the viewer exited ({server.process.returncode})", file=sys.stderr)
    return 1


def cmd_export(args: argparse.Namespace) -> int:
    from emulator.view.show import finished_run
    from ground.outputs.export import write_geojson, write_kml, write_mcap

    run = finished_run(args.run_dir)
    fmt: str = args.format
    out: Path = args.out or run.run_dir / f"flight.{fmt}"
    if fmt == "rrd":
        from ground.outputs.rerun_view import RerunView

        if not run.rows:
            raise ValueError(f"{run.run_dir}: the run has no rows to export")
        view = RerunView.to_file(str(out), run.scene.sysids, recording_id=run.recording_id)
        for batch in run.batches():
            view.send(batch)
        view.close()
    else:
        tracks = run.tracks()
        writers: dict[str, Callable[[Any, Path], Path]] = {
            "geojson": write_geojson,
            "kml": write_kml,
            "mcap": write_mcap,
        }
        writers[fmt](tracks, out)
    print(f"{fmt} -> {out}")
    return 0
