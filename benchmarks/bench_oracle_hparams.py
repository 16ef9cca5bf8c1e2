"""Why the Oracle's pre-training collapses in a building: its Appendix C SAC against one
change at a time (Chapter 5, the Oracle's sanity check).

    .venv/bin/python benchmarks/bench_oracle_hparams.py [--building seminar_centre] [--days 4] [--periods 10]
        [--variants tuned lr_3e-4 reward_scale_2] [--out benchmarks/results/oracle_hparams/seminar_centre.json]

Each variant pre-trains the Oracle exactly as ``run_building(controller="oracle")`` does
(:func:`thesislib.agents.model_free.run_oracle`, the same building, period, seed and
passes), with the building's tuned column of Table "SAC Oracle hyperparameters"
(:data:`~thesislib.experiments.ch05_runs.ORACLE_SAC`) changed in one field. Recorded per
pass: the whole-period reward (unscaled, as the notebook's ``oracle_pretraining`` table),
and the share of the executed actions within 0.01 of a bound of [-1, 1] (a policy whose
tanh has saturated executes bang-bang actions and stops exploring). Then the same for the
scored deterministic pass. One JSON per building, written after every variant; a rerun
skips the variants already there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

#: one change to the tuned column each ({} = the tuned column itself)
VARIANTS = {
    "tuned": {},
    "lr_3e-4": {"lr": 3e-4},  # the Mixed-Use column's step size (the tuned Seminar Centre's: 8e-3)
    "reward_scale_2": {"reward_scale": 2.0},  # the Mixed-Use column's and online SAC's reward scale
    "batch_256": {"batch_size": 256},
}


def saturation(actions: np.ndarray) -> float:
    return float((np.abs(actions) >= 0.99).mean())


def one_variant(building_name: str, days: int, periods: int, seed: int, change: dict) -> dict:
    import torch

    from thesislib.agents.model_free import run_oracle
    from thesislib.envs.buildings.interface import STEPS_PER_DAY
    from thesislib.experiments.ch05_runs import _building, oracle_config
    from thesislib.utils import seed_everything

    seed_everything(seed)
    torch.set_num_threads(1)
    sac = dataclasses.replace(oracle_config(building_name), **change)
    steps = days * STEPS_PER_DAY
    actions: list[np.ndarray] = []
    t0 = time.perf_counter()
    with _building(building_name, days, (1, 1), seed, None) as building:
        step = building.step

        def logged(a):
            actions.append(np.asarray(a, np.float32))
            return step(a)

        building.step = logged
        log, _, curve = run_oracle(building, steps=steps, periods=periods, seed=seed, sac=sac)
    acts = np.array(actions)
    passes = [acts[k * steps:(k + 1) * steps] for k in range(periods + 1)]
    return {"sac": dataclasses.asdict(sac), "pretrain_rewards": curve,
            "deployed_reward": float(sum(i["reward"] for i in log)),
            "saturated_share_by_pass": [saturation(p) for p in passes],
            "mean_action_by_pass": [float(p.mean()) for p in passes], "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--building", default="seminar_centre")
    ap.add_argument("--days", type=int, default=4, help="the period (default's 4 January days)")
    ap.add_argument("--periods", type=int, default=10, help="pre-training passes (default's 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default=None, help="default: benchmarks/results/oracle_hparams/<building>.json")
    args = ap.parse_args(argv)
    out = Path(args.out or f"benchmarks/results/oracle_hparams/{args.building}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    settings = {"building": args.building, "days": args.days, "periods": args.periods, "seed": args.seed}
    saved = json.loads(out.read_text()) if out.exists() else {}
    if saved.get("settings") != settings:
        saved = {"settings": settings, "variants": {}}
    for name in args.variants:
        if name in saved["variants"]:
            continue
        r = one_variant(args.building, args.days, args.periods, args.seed, VARIANTS[name])
        saved["variants"][name] = r
        saved["date"] = time.strftime("%Y-%m-%d")
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(saved, indent=1) + "\n")
        tmp.replace(out)
        print(f"{name:>16}: passes " + " ".join(f"{v:.3g}" for v in r["pretrain_rewards"])
              + f"; deployed {r['deployed_reward']:.3g}; saturated "
              + " ".join(f"{v:.2f}" for v in r["saturated_share_by_pass"]) + f"; {r['seconds']:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
