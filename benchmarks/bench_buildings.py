"""Validation and speed of the Chapter 5 buildings on EnergyPlus 25.2.

    .venv/bin/python benchmarks/bench_buildings.py [--days 365]   # the shipped Energym files ($THESISLIB_ENERGYM overrides)

For each Energym building (transitioned from 9.5, :mod:`thesislib.envs.buildings.transition`)
and the default OfficeMedium: a run of ``--days`` days at a constant mid-range action
(every setpoint at the middle of its range), reporting simulated steps per second, the
range of the mean zone temperature, HVAC energy and gas, and EnergyPlus's severe-error
count; then a one-week run at the lowest and highest thermostat settings, to check that
setpoint changes move zone temperatures. Writes ``benchmarks/results/buildings.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from thesislib.envs.buildings.energym import BUILDINGS, EnergymBuilding
from thesislib.envs.buildings.office import OfficeBuilding


def run(building, action) -> dict:
    start = time.perf_counter()
    building.reset()
    temps, elec, gas, done = [], 0.0, 0.0, False
    while not done:
        _, _, term, trunc, info = building.step(action)
        temps.append(info["zone_temperatures"].mean())
        elec += float(info["energy_kwh"])
        gas += float(info.get("gas_kwh", 0.0))
        done = term or trunc
    wall = time.perf_counter() - start
    building.close()
    return {"steps": len(temps), "wall_s": wall, "steps_per_s": len(temps) / wall,
            "T_min": float(np.min(temps)), "T_mean": float(np.mean(temps)), "T_max": float(np.max(temps)),
            "electricity_mwh": elec / 1e3, "gas_mwh": gas / 1e3}


def severe_errors(workdir: Path) -> int:
    err = next(workdir.rglob("eplusout.err"), None)
    return err.read_text(errors="replace").count("** Severe  **") if err else -1


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--days", type=int, default=365)
    ap.add_argument("--out", default="benchmarks/results/buildings.json")
    ap.add_argument("--only", nargs="*", help="a subset of the buildings (default: all, and the office)")
    args = ap.parse_args()
    work = Path("benchmarks/results/eplus")
    out = {}
    for name in (n for n in BUILDINGS if not args.only or n in args.only):
        b = EnergymBuilding(name, days=args.days, workdir=work / name)
        thermostats = np.array(["Thermostat" in c for c in b.controls])
        res = run(b, np.zeros(b.action_dim))
        res |= {"controls": b.action_dim, "zones": len(b.zones), "obs_dim": b.obs_dim,
                "severe_errors": severe_errors(work / name), "transition_edits": len(b.report.edits)}
        for level in (-1.0, 1.0):  # thermostats at 16 / 26 C for a summer week, the rest mid-range
            a = np.where(thermostats, level, 0.0)
            wk = run(EnergymBuilding(name, days=7, start=(1, 7), workdir=work / f"{name}-{level:+.0f}"), a)
            res[f"week_T_mean_at_{'low' if level < 0 else 'high'}"] = wk["T_mean"]
        out[name] = res
        print(name, json.dumps(res))
    if not args.only or "office_mediterranean" in args.only:
        office = OfficeBuilding("mediterranean", days=args.days, workdir=work / "office")
        out["office_mediterranean"] = run(office, np.zeros(office.action_dim))
        print("office_mediterranean", json.dumps(out["office_mediterranean"]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
