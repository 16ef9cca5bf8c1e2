"""Estimate the `long` preset's wall time from the measured runs of `default`.

`long` is `default` with every walker run of Chapters 3 and 4 trained 30k updates
instead of 8k (evaluated every 3k instead of every 2k), and Chapter 5 over 10 days
instead of 4 with the agent decomposition and the system-ID curve to 72 h with 5 runs
(``thesislib/presets.py``). This script reads the wall times that the cached `default`
runs recorded (``result.json``'s ``wall_time_s``), scales each walker training run by the
ratio of updates, and scales a chapter's measured regeneration time by the ratio of its
summed run times, long over default::

    .venv/bin/python benchmarks/estimate_long.py --results results \\
        --wall-min 2=8.1 3=96 4=87.6 5=<Chapter 5's minutes> --out benchmarks/results/long-estimate.json

The ratio of updates bounds the training cost from above (evaluations grow by 10/4, not
30/8), and the runs that `long` shares with `default` (the maze, the collections) count
once in both, so Chapters 3-4's estimates bound the compute from above. Chapter 5's
scales each controller's recorded cost per simulated day to `long`'s 10 days and grid
(:func:`chapter5_ratio`). None is a measurement.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

from thesislib.presets import WALKER_STEPS_LONG, get_preset  # noqa: E402

#: run folders of the training runs whose walker members `long` trains longer
TRAINING_RUNS = {3: "thesislib.training.train_run", 4: "thesislib.experiments.ch04_runs.pomdp_run"}
_DEFAULT, _LONG = get_preset("default"), get_preset("long")
DEFAULT_STEPS, LONG_STEPS = _DEFAULT.partial.fb.learning_steps, WALKER_STEPS_LONG[0]
#: the domain whose runs `long` trains longer (its Chapter 3 budget's domain)
(LONG_DOMAIN,) = {domain for domain, _, _ in _LONG.conservative.domain_budgets}


def _find(config, key):
    if isinstance(config, dict):
        if key in config:
            return config[key]
        for value in config.values():
            found = _find(value, key)
            if found is not None:
                return found
    return None


def latest_runs(folder: Path, fields: tuple[str, ...] = ("domain", "steps")) -> list[dict]:
    """The finished runs of ``folder`` made by its most recent code (the fingerprint of the
    newest ``result.json``), each with its config's ``fields`` and its wall time: older
    fingerprints are cache entries no request reads."""
    by_code: dict[str, list[dict]] = defaultdict(list)
    newest: dict[str, float] = {}
    for result in folder.glob("*/result.json"):
        r = json.loads(result.read_text())
        config = json.loads((result.parent / "config.json").read_text())["config"]
        by_code[r["code"]].append({**{f: _find(config, f) for f in fields}, "wall_time_s": float(r["wall_time_s"])})
        newest[r["code"]] = max(newest.get(r["code"], 0.0), result.stat().st_mtime)
    if not by_code:
        raise SystemExit(f"no finished runs under {folder}: regenerate the chapter at `default` first")
    return by_code[max(newest, key=newest.get)]


def compute_ratio(runs: list[dict], domain: str = LONG_DOMAIN, steps_from: int = DEFAULT_STEPS,
                  steps_to: int = LONG_STEPS) -> tuple[float, float, float]:
    """(default's summed run time, long's, their ratio): each ``domain`` run trained
    ``steps_from`` updates costs ``steps_to / steps_from`` times as much at `long`."""
    scale = steps_to / steps_from
    before = sum(r["wall_time_s"] for r in runs)
    after = sum(r["wall_time_s"] * (scale if r["domain"] == domain and r["steps"] == steps_from else 1.0)
                for r in runs)
    return before, after, after / before


#: Chapter 5's run folders: the building runs and the system-ID curves
CH5_RUNS = "thesislib.experiments.ch05_runs.run_building"
CH5_SYSID = "thesislib.experiments.ch05_runs.system_id_curve"
#: the decomposition's cells, charged at a PEARL run's cost: PEARL commissioned by the
#: random walk costs that; the deterministic-MPPI and random-shooting cells cost less
#: (one network and particle; one evaluation instead of 5 MPPI iterations), so their
#: share of the estimate is an upper bound
DECOMPOSITION_VARIANTS = ("det_mppi", "prob_rs", "pearl_rw")
#: `long`'s PEARL particles over `default`'s (10 / 5): a PEARL run (and so a decomposition
#: cell, charged at its cost) and a system-ID curve (max-variance commissioning plans
#: through the particles) recorded at `default` are scaled by it. Planning grows at most
#: linearly in the particles (measured: twice the particles, 1.75 times an action,
#: ``benchmarks/results/pearl-particles-cpu.json``), so this share is an upper bound.
PARTICLE_SCALE = _LONG.buildings.pearl.particles / _DEFAULT.buildings.pearl.particles


def _grid_cost(bcfg, per_day: dict[tuple[str, str], float]) -> tuple[float, int]:
    """(seconds, runs) of every building run of ``bcfg``'s grid at ``per_day`` s a simulated day."""
    from thesislib.experiments import ch05

    specs = ch05.build_grid(bcfg, bcfg.buildings, bcfg.decomposition_building).building
    total = 0.0
    for spec in specs:
        key = ("pearl" if spec.config.controller in DECOMPOSITION_VARIANTS else spec.config.controller,
               spec.config.building)
        if key not in per_day:
            raise SystemExit(f"no recorded Chapter 5 run of {key[0]} in {key[1]}: regenerate the chapter at "
                             "`default` first")
        total += per_day[key] * bcfg.simulated_days
    return total, len(specs)


def chapter5_ratio(results: Path) -> tuple[float, float, float, str]:
    """(default's summed run time, long's estimate, their ratio, the basis) for Chapter 5.

    Each (controller, building) costs its recorded seconds per simulated day: for `long`,
    from runs of `long`'s period where the cache holds them, else from `default`'s. Both
    presets' grids are summed at those costs (a decomposition cell at PEARL's, an upper
    bound: :data:`DECOMPOSITION_VARIANTS`), and `default`'s system-ID curves scale by their
    longest commissioning and their number of runs. PEARL's and the system-ID curves' costs
    recorded at `default` also scale by :data:`PARTICLE_SCALE`. Costs that grow with the data (SAC's
    daily epochs over its whole buffer, the models' refits) grow faster than the period,
    and fixed ones (EnergyPlus's start) do not grow at all, so where a cost is scaled
    rather than recorded the estimate has no bound direction."""
    runs = latest_runs(results / CH5_RUNS, ("controller", "building", "days"))
    bd, bl = _DEFAULT.buildings, _LONG.buildings

    def per_day(days: int) -> dict[tuple[str, str], float]:
        out: dict[tuple[str, str], list[float]] = defaultdict(list)
        for r in runs:
            if r["days"] == days:
                out[(r["controller"], r["building"])].append(r["wall_time_s"] / days)
        return {k: sum(v) / len(v) for k, v in out.items()}

    at_default = per_day(bd.simulated_days)
    if not at_default:
        raise SystemExit(f"no Chapter 5 runs of {bd.simulated_days} days under {results / CH5_RUNS}: regenerate "
                         "the chapter at `default` first")
    recorded_long = per_day(bl.simulated_days)
    scaled = {k: v * (PARTICLE_SCALE if k[0] == "pearl" else 1.0) for k, v in at_default.items()}
    at_long = {**scaled, **recorded_long}
    before, n_default = _grid_cost(bd, at_default)
    after, n_long = _grid_cost(bl, at_long)
    sysid = sum(r["wall_time_s"] for r in latest_runs(results / CH5_SYSID, ("hours",))
                if list(r["hours"] or ()) == list(bd.system_id_hours))
    sysid_scale = ((max(bl.system_id_hours) / max(bd.system_id_hours)) * (bl.system_id_runs / bd.system_id_runs)
                   * PARTICLE_SCALE)
    recorded = sum(k in recorded_long for k in at_long)
    basis = (f"{n_long} building runs of {bl.simulated_days} days against default's {n_default} of "
             f"{bd.simulated_days}, at each controller's recorded cost per day ({recorded} of {len(at_long)} "
             f"controller-building pairs recorded at {bl.simulated_days} days, the rest scaled from "
             f"{bd.simulated_days}; PEARL's scaled runs x {PARTICLE_SCALE:.3g} for long's particles), and the "
             f"system-ID curves x {sysid_scale:.3g}")
    before, after = before + sysid, after + sysid * sysid_scale
    return before, after, after / before, basis


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--wall-min", nargs="+", required=True, metavar="CHAPTER=MINUTES",
                    help="each chapter's measured `default` regeneration time")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    walls = {int(k): float(v) for k, v in (item.split("=") for item in args.wall_min)}
    out = {"default_minutes": walls, "chapters": {}}
    for chapter, minutes in sorted(walls.items()):
        if chapter in TRAINING_RUNS:
            runs = latest_runs(args.results / TRAINING_RUNS[chapter])
            before, after, ratio = compute_ratio(runs)
            basis = f"{len(runs)} runs, summed {before / 3600:.2f} h at default, {after / 3600:.2f} h at long"
        elif chapter == 5:
            _, _, ratio, basis = chapter5_ratio(args.results)
        else:
            ratio, basis = 1.0, "unchanged"
        out["chapters"][chapter] = {"default_min": minutes, "ratio": round(ratio, 3),
                                    "long_min": round(minutes * ratio, 1), "basis": basis}
    out["long_hours"] = round(sum(c["long_min"] for c in out["chapters"].values()) / 60, 2)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
