"""`tsitl report RUN_DIR`: one self-contained HTML page of a run, its verdict first.

The page opens with the verdict: whether the run is complete, its lost slots
and availability, its digest against the shipped reference (MATCH, DIFFER, or
why there is none to compare with), and each warning in words. Then the
summary with values for people (dates, durations, units, yes/no), the fault
windows, the figures (embedded, base64 PNG), what made the run and its
scenario file: it opens without a network or any file beside it.
"""

from __future__ import annotations

import base64
import contextlib
import html
import json
import math
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "FIGURES",
    "Reference",
    "Verdict",
    "cell",
    "human",
    "run_record",
    "verdict",
    "write_report",
]

#: The run's figures, in the page's order.
FIGURES = ("error.png", "consistency.png", "tracks.png")
#: availability under this is a warning of its own
AVAILABLE_FROM = 0.9
_UNITS = (("_m2", "m²"), ("_ms", "ms"), ("_m", "m"), ("_s", "s"))


MINUTE = 60


def duration(seconds: float) -> str:
    """``seconds`` for people: 0.41 s, 12.3 s, 4 min 05 s, 2 h 03 min."""
    if seconds < MINUTE:
        return f"{seconds:.3g} s"
    minutes, s = divmod(round(seconds), MINUTE)
    if minutes < MINUTE:
        return f"{minutes} min {s:02d} s"
    hours, minutes = divmod(minutes, MINUTE)
    return f"{hours} h {minutes:02d} min"


def _number(key: str, value: float) -> str:
    if key.endswith("unix_s"):
        return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(value))
    if key in ("wall_s", "ground_cpu_s", "ground_cpu_flying_s"):
        return duration(value)
    if not math.isfinite(value) or not isinstance(value, float):
        return str(value)
    if key in ("availability", "within_3sigma_h"):
        return f"{value:.1%}"
    unit = next((u for suffix, u in _UNITS if key.endswith(suffix)), "")
    return f"{value:.6g} {unit}".rstrip()


def human(key: str, value: Any) -> str:
    """One summary value for people, by its key: units, dates, durations, yes/no."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return _number(key, value)
    if isinstance(value, dict | list):  # a table of its own on the page: ``cell``
        return json.dumps(value)
    return str(value)


@dataclass(frozen=True)
class Verdict:
    """What the page says first."""

    complete: bool
    frames: int
    frames_planned: int
    lost_slots: int
    availability: float
    #: MATCH, DIFFER or NONE, and the sentence that says against what
    digest_word: str
    digest_note: str
    warnings: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return self.complete and not self.warnings and self.digest_word != "DIFFER"


#: compares a run with a reference (its record and summary): MATCH, DIFFER or NONE, and why
Reference = Callable[[dict[str, Any], dict[str, Any]], tuple[str, str]]


def _no_reference(_record: dict[str, Any], _summary: dict[str, Any]) -> tuple[str, str]:
    return "NONE", "not compared with a reference"


def verdict(
    summary: dict[str, Any], record: dict[str, Any], reference: Reference = _no_reference
) -> Verdict:
    """The verdict of a run from its summary and its record; ``reference`` says whether its
    digest is the shipped one (emulator.modes.verify.reference_verdict)."""
    warnings = list(summary.get("warnings", []))
    complete = bool(summary.get("complete"))
    frames, planned = int(summary.get("frames", 0)), int(summary.get("frames_planned", 0))
    if not complete:
        warnings.insert(0, f"the run is not complete: {frames} of {planned} frames flown")
    availability = float(summary.get("availability") or 0.0)
    if availability < AVAILABLE_FROM:
        warnings.append(
            f"availability {availability:.1%}: the leader had a usable fix in "
            f"{summary.get('fixes', 0)} of {frames} frames"
        )
    lost = int(summary.get("lost_slots", 0))
    if lost and not any("lost" in w for w in warnings):
        warnings.append(f"{lost} member slots were lost (their beacon did not reach the leader)")
    word, note = reference(record, summary)
    return Verdict(complete, frames, planned, lost, availability, word, note, tuple(warnings))


def cell(key: str, value: Any) -> str:
    """One value as HTML: a mapping as a table of its own, a list of mappings as a table
    with a column per key, any other list joined, a scalar by :func:`human`."""
    if isinstance(value, str) and value[:1] in "{[":  # the record keeps its JSON as text
        with contextlib.suppress(ValueError):
            value = json.loads(value)
    if isinstance(value, dict) and value:
        return _table(list(value.items()))
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        keys = list(dict.fromkeys(k for v in value for k in v))
        head = "".join(f"<th>{html.escape(str(k))}</th>" for k in keys)
        body = "".join(
            "<tr>" + "".join(f"<td>{cell(k, v.get(k))}</td>" for k in keys) + "</tr>" for v in value
        )
        return f"<table><tr>{head}</tr>{body}</table>"
    if isinstance(value, list):
        return html.escape(", ".join(human(key, v) for v in value))
    return html.escape(human(key, value))


def _table(rows: list[tuple[str, Any]]) -> str:
    body = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{cell(str(k), v)}</td></tr>" for k, v in rows
    )
    return f"<table>{body}</table>"


def run_record(run_dir: Path) -> dict[str, Any]:
    store = run_dir / "metrics.sqlite"
    if not store.exists():
        return {}
    with sqlite3.connect(store) as db:
        cur = db.execute("SELECT * FROM run")
        row = cur.fetchone()
        return {} if row is None else dict(zip([d[0] for d in cur.description], row, strict=True))


def _verdict_html(v: Verdict) -> list[str]:
    colour = "#e6f4ea;border:2px solid #2e7d32" if v.ok else "#fff3cd;border:2px solid #e0b400"
    head = "Complete" if v.complete else "Not complete"
    facts = (
        f"{v.frames} of {v.frames_planned} frames, {v.lost_slots} lost slots, "
        f"availability {v.availability:.1%}"
    )
    digest_colour = {"MATCH": "#2e7d32", "DIFFER": "#c62828"}.get(v.digest_word, "#555")
    out = [
        f"<div class='verdict' style='background:{colour};padding:0.8em'>",
        f"<p style='font-size:1.3em;margin:0'><b>{head}</b>: {html.escape(facts)}</p>",
        f"<p><b style='color:{digest_colour}'>{v.digest_word}</b> {html.escape(v.digest_note)}</p>",
    ]
    if v.warnings:
        out.append("<ul>")
        out += [f"<li class='warning'>{html.escape(w)}</li>" for w in v.warnings]
        out.append("</ul>")
    else:
        out.append("<p>No warnings.</p>")
    out.append("</div>")
    return out


def write_report(
    run_dir: Path, out: Path | None = None, reference: Reference = _no_reference
) -> Path:
    """Write RUN_DIR/report.html (or ``out``); the path written."""
    summary_path = run_dir / "summary.json"
    if not summary_path.exists():
        raise ValueError(f"{run_dir}: no summary.json: the run has not finished")
    summary = json.loads(summary_path.read_text())
    windows = summary.pop("fault_windows", [])
    record = run_record(run_dir)
    scenario_name = Path(str(record.get("scenario_path", "run"))).stem
    title = f"telemetric-sitl: {scenario_name}, run {run_dir.resolve().name}"
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
        "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;"
        "padding:2px 8px;text-align:left;font-size:13px}th{background:#f4f4f4}"
        "img{max-width:100%;border:1px solid #eee}pre{background:#f8f8f8;padding:1em;"
        "overflow:auto;font-size:12px}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        *_verdict_html(verdict(summary, record, reference)),
        f"<p><code>{html.escape(str(record.get('command', '')))}</code></p>",
    ]
    summary.pop("warnings", None)
    parts += ["<h2>Summary</h2>", _table(list(summary.items()))]
    if windows:
        parts += ["<h2>Fault windows</h2>", cell("fault_windows", windows)]
    parts.append("<h2>Figures</h2>")
    for name in FIGURES:
        png = run_dir / name
        if png.exists():
            data = base64.b64encode(png.read_bytes()).decode()
            parts.append(f"<h3>{name}</h3><img alt='{name}' src='data:image/png;base64,{data}'>")
    if record:
        rows = [(k, v) for k, v in record.items() if k != "versions"]
        parts += ["<h2>What made the run</h2>", _table(rows)]
        if record.get("versions"):
            parts += ["<h3>Versions</h3>", cell("versions", record["versions"])]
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
