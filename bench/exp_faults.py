"""The fault experiment of docs/FAULTS.md: fix error against jammer distance and clock drift.

Run with ``.venv/bin/python bench/exp_faults.py [--out docs] [--workers N]``.
Every point is one cell of a campaign (`emulator.study.campaign`, on a local
Dask cluster): 30 s of the paper's straight leg (300 frames) in memory,
k = 0, an ideal leader clock but for the fault. Prints a table per
experiment and writes the plots ``OUT/img/fault_jammer.png`` and
``OUT/img/fault_ppm.png``; the campaign's own table goes to
``OUT/../runs/exp-faults`` (or ``--campaign DIR``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pymap3d

from emulator.devices.channel import RadioChannel
from emulator.devices.fault_plan import Jammer
from emulator.plan.scenario import DEFAULT_SCENARIO, load_scenario
from emulator.study.campaign import Grid, run_campaign
from emulator.truth.trajectory import FormationFlight
from protocol.units import C_MPS

#: the leader's clock without its offset and drift: only the fault moves it
IDEAL_CLOCK = {"leader_clock": {"offset_s": 0.0, "drift": 0.0}}
DISTANCES_KM = (0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
PPMS = (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0)


def _variant(faults: list[dict[str, Any]], bias_rate: str = "estimate") -> str:
    overlay = {**IDEAL_CLOCK, "fix": {"bias_rate": bias_rate}, "faults": faults}
    return json.dumps(overlay, sort_keys=True)


def variants() -> tuple[list[tuple[str, str]], dict[str, float]]:
    """The campaign's variants (a jammer north of the leader at each distance; a clock
    ppm with and without the bias-rate correction), and each jammer's SINR, dB."""
    sc = load_scenario()
    flight = FormationFlight(sc)
    mid = flight.states([15.0])
    lat, lon, h = mid.geodetic[0, 0]
    link = RadioChannel((), sc.radio, 0, sc.tdma.frame_ms / 1000.0)
    out, sinr = [], {}
    for d_km in DISTANCES_KM:
        x, y, z = pymap3d.enu2ecef(0.0, d_km * 1e3, 0.0, lat, lon, h)  # north of the leader at 15 s
        km = [float(x) / 1e3, float(y) / 1e3, float(z) / 1e3]
        jammer = {
            "kind": "jammer",
            "position_ecef_km": km,
            "power_dbm": 40.0,
            "bandwidth_mhz": 20.0,
        }
        f = Jammer(position_ecef_km=(km[0], km[1], km[2]), power_dbm=40.0)
        # the farthest member, ZP_4
        sinr[f"jam{d_km:g}"] = float(
            link.sinr_db(f, mid.position[0, 4], mid.position[0, 0], np.array(km) * 1e3)
        )
        out.append((f"jam{d_km:g}", _variant([jammer])))
    for value in PPMS:
        for mode in ("estimate", "off"):
            fault = {"kind": "clock_ppm", "start_s": 0.0, "ppm": value}
            out.append((f"ppm{value:g}{mode}", _variant([fault], bias_rate=mode)))
    return out, sinr


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--campaign", type=Path, default=Path("runs/exp-faults"))
    parser.add_argument("--workers", type=int, default=None, help="default: the cores")
    args = parser.parse_args()
    img = args.out / "img"
    img.mkdir(parents=True, exist_ok=True)
    named, sinr = variants()
    grid = Grid(DEFAULT_SCENARIO, (("duration_s", 30.0),), (), tuple(named))
    result = run_campaign(grid, args.campaign, workers=args.workers)
    print(f"campaign: {result['cells']} cells, {result['ran']} run now, {result['wall_s']:.1f} s")
    rows = {c.variant: r for c, r in zip(grid.cells(), _rows(args.campaign, grid), strict=True)}
    jam = [(d, sinr[f"jam{d:g}"], rows[f"jam{d:g}"]) for d in DISTANCES_KM]
    drift = [(v, m, rows[f"ppm{v:g}{m}"]) for v in PPMS for m in ("estimate", "off")]
    print("jammer 40 dBm EIRP, 20 MHz, north of the leader; SINR of ZP_4's link at 15 s")
    print(f"{'km':>6}{'SINR dB':>9}{'avail':>8}{'mean m':>12}{'rms m':>12}")
    for d, sinr, s in jam:
        print(
            f"{d:>6g}{sinr:>9.1f}{s['availability']:>8.3f}{_f(s['error_mean_m']):>12}{_f(s['error_rms_m']):>12}"
        )
    print("\nleader clock frequency offset, whole segment; bias rate estimated or not (snapshot)")
    print(f"{'ppm':>8}{'bias rate':>10}{'spread m':>10}{'mean m':>12}{'bias rms m':>12}")
    for v, mode, s in drift:
        spread = C_MPS * v * 1e-6 * 0.06
        print(
            f"{v:>8g}{mode:>10}{spread:>10.3g}{_f(s['error_mean_m']):>12}{_f(s['bias_error_rms_m']):>12}"
        )

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    d = [x[0] for x in jam]
    ax[0].loglog(d, [max(float(x[2]["error_mean_m"] or math.nan), 1e-9) for x in jam], "o-")
    ax[0].set_xlabel("jammer distance, km")
    ax[0].set_ylabel("mean fix error, m")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[1].semilogx(d, [float(x[2]["availability"]) for x in jam], "o-", label="availability")  # type: ignore[arg-type]
    ax2 = ax[1].twinx()
    ax2.semilogx(d, [x[1] for x in jam], "s--", color="C1", label="SINR, dB")
    ax[1].set_xlabel("jammer distance, km")
    ax[1].set_ylabel("availability")
    ax2.set_ylabel("SINR of the farthest member, dB")
    ax[1].grid(True, which="both", alpha=0.3)
    fig.suptitle("A 10 W, 20 MHz jammer against the 2.4 GHz ranging links")
    fig.tight_layout()
    fig.savefig(img / "fault_jammer.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for mode, style in (("estimate", "o-"), ("off", "s--")):
        sel = [x for x in drift if x[1] == mode]
        ax.loglog(
            [x[0] for x in sel],
            [max(float(x[2]["error_mean_m"] or math.nan), 1e-9) for x in sel],
            style,
            label=f"bias rate {mode}",
        )
    ax.set_xlabel("leader clock frequency offset, ppm")
    ax.set_ylabel("mean fix error, m")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("Clock drift: snapshot fix against a bias-rate correction")
    fig.tight_layout()
    fig.savefig(img / "fault_ppm.png", dpi=110)
    plt.close(fig)
    print(f"\nplots -> {img}/fault_jammer.png, fault_ppm.png")
    return 0


def _rows(out: Path, grid: Grid) -> list[dict[str, Any]]:
    return [json.loads((out / "cells" / f"{c.key}.json").read_text()) for c in grid.cells()]


def _f(v: object) -> str:
    return "n/a" if v is None else f"{float(v):.3g}"  # type: ignore[arg-type]


if __name__ == "__main__":
    sys.exit(main())
