"""The fault experiment of docs/FAULTS.md: fix error against jammer distance and clock drift.

Run with ``.venv/bin/python bench/exp_faults.py [--out docs]``. Every point is
one in-process run (`tsitl simulate`) of 30 s of the paper's straight leg
(300 frames), k = 0, ideal member clocks. Prints a table per experiment and
writes the plots ``OUT/img/fault_jammer.png`` and ``OUT/img/fault_ppm.png``.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pymap3d
from emulator.trajectory import FormationFlight

from emulator.devices.channel import RadioChannel
from emulator.runtime.options import GroundOptions
from emulator.runtime.simulate import simulate
from emulator.truth.scenario import DEFAULT_SCENARIO, load_scenario
from protocol.units import C_MPS

IDEAL = ("offset_s = 2.5e-6", "offset_s = 0.0"), ("drift = 1.0e-11", "drift = 0.0")


def run(tmp: Path, name: str, faults: str, *, bias_rate: str = "estimate") -> dict[str, object]:
    text = DEFAULT_SCENARIO.read_text()
    for old, new in IDEAL:
        text = text.replace(old, new)
    text = text.replace('bias_rate = "estimate"', f'bias_rate = "{bias_rate}"')
    path = tmp / f"{name}.toml"
    path.write_text(text + "\n" + faults)
    return simulate(GroundOptions(scenario=path, duration_s=30.0, run_dir=tmp / name))


def jammer(tmp: Path) -> list[tuple[float, float, dict[str, object]]]:
    sc = load_scenario()
    flight = FormationFlight(sc)
    mid = flight.states([15.0])
    lat, lon, h = mid.geodetic[0, 0]
    link = RadioChannel((), sc.radio, 0, sc.tdma.frame_ms / 1000.0)
    out = []
    for d_km in (0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0):
        x, y, z = pymap3d.enu2ecef(0.0, d_km * 1e3, 0.0, lat, lon, h)  # north of the leader at 15 s
        fault = (
            f'[[faults]]\nkind = "jammer"\nposition_ecef_km = [{x / 1e3}, {y / 1e3}, {z / 1e3}]\n'
            "power_dbm = 40.0\nbandwidth_mhz = 20.0\n"
        )
        from emulator.scenario import FaultConfig

        f = FaultConfig("jammer", position_ecef_km=(x / 1e3, y / 1e3, z / 1e3), power_dbm=40.0)
        sinr = link.sinr_db(
            f, mid.position[0, 4], mid.position[0, 0], np.array([x, y, z])
        )  # the farthest member, ZP_4
        out.append((d_km, sinr, run(tmp, f"jam{d_km:g}", fault)))
    return out


def ppm(tmp: Path) -> list[tuple[float, str, dict[str, object]]]:
    out = []
    for value in (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0):
        fault = f'[[faults]]\nkind = "clock_ppm"\nstart_s = 0.0\nppm = {value}\n'
        for mode in ("estimate", "off"):
            out.append((value, mode, run(tmp, f"ppm{value:g}{mode}", fault, bias_rate=mode)))
    return out


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("docs"))
    args = parser.parse_args()
    img = args.out / "img"
    img.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        jam = jammer(tmp)
        drift = ppm(tmp)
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


def _f(v: object) -> str:
    return "n/a" if v is None else f"{float(v):.3g}"  # type: ignore[arg-type]


if __name__ == "__main__":
    sys.exit(main())
