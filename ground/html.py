"""`tsitl report RUN_DIR`: one self-contained HTML page of a run.

The figures embedded (base64 PNG), the summary as a table, the fault windows,
the run's record (what made it) and its scenario file: it opens without a
network or any file beside it.
"""

from __future__ import annotations

import base64
import html
import json
import sqlite3
from pathlib import Path
from typing import Any

__all__ = ["FIGURES", "write_report"]

#: The run's figures, in the page's order.
FIGURES = ("error.png", "consistency.png", "tracks.png")


def _table(rows: list[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f"<table>{body}</table>"


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict | list):
        return json.dumps(v)
    return str(v)


def _record(run_dir: Path) -> dict[str, Any]:
    store = run_dir / "metrics.sqlite"
    if not store.exists():
        return {}
    with sqlite3.connect(store) as db:
        cur = db.execute("SELECT * FROM run")
        row = cur.fetchone()
        return {} if row is None else dict(zip([d[0] for d in cur.description], row, strict=True))


def write_report(run_dir: Path, out: Path | None = None) -> Path:
    """Write RUN_DIR/report.html (or ``out``); the path written."""
    summary_path = run_dir / "summary.json"
    if not summary_path.exists():
        raise ValueError(f"{run_dir}: no summary.json: not a finished run directory")
    summary = json.loads(summary_path.read_text())
    windows = summary.pop("fault_windows", [])
    record = _record(run_dir)
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>telemetric-sitl run {html.escape(run_dir.name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
        "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;"
        "padding:2px 8px;text-align:left;font-size:13px}th{background:#f4f4f4}"
        "img{max-width:100%;border:1px solid #eee}pre{background:#f8f8f8;padding:1em;"
        "overflow:auto;font-size:12px}</style></head><body>",
        f"<h1>Run {html.escape(run_dir.name)}</h1>",
        f"<p>{html.escape(str(record.get('command', '')))}</p>",
    ]
    for warning in summary.get("warnings", []):
        parts.append(
            "<p class='warning' style='background:#fff3cd;border:1px solid #e0b400;"
            f"padding:0.6em'><b>Warning.</b> {html.escape(warning)}</p>"
        )
    parts += ["<h2>Summary</h2>", _table([(k, _value(v)) for k, v in summary.items()])]
    if windows:
        keys = list(windows[0])
        head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(_value(w.get(k)))}</td>" for k in keys) + "</tr>"
            for w in windows
        )
        parts += ["<h2>Fault windows</h2>", f"<table><tr>{head}</tr>{body}</table>"]
    parts.append("<h2>Figures</h2>")
    for name in FIGURES:
        png = run_dir / name
        if png.exists():
            data = base64.b64encode(png.read_bytes()).decode()
            parts.append(f"<h3>{name}</h3><img alt='{name}' src='data:image/png;base64,{data}'>")
    if record:
        parts += ["<h2>What made the run</h2>", _table([(k, _value(v)) for k, v in record.items()])]
        scenario = Path(str(record.get("scenario_path", "")))
        if scenario.is_file():
            parts += [
                f"<h2>Scenario {html.escape(scenario.name)}</h2>",
                f"<pre>{html.escape(scenario.read_text())}</pre>",
            ]
    parts.append("</body></html>")
    path = out or run_dir / "report.html"
    path.write_text("\n".join(parts))
    return path
