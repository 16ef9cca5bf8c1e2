"""Why PEARL's system-ID model loses to "no change" one step ahead (Chapter 5, system ID).

    .venv/bin/python benchmarks/bench_sysid_one_step.py [--building mixed_use] [--hours 24] [--seeds 3]
        [--strategy max_variance] [--out benchmarks/results/sysid_one_step.json]

For each seed it commissions a building as :func:`thesislib.experiments.ch05_runs.system_id_curve`
does (``--strategy``'s exploration, the model refit after every step, ``--hours`` long),
recording the trajectory, and then holds out one day of the RBC. Each model of
:data:`VARIANTS` is then trained from its own initial weights on that same commissioning
trajectory, fed to it transition by transition with PEARL's refit after every step, so that
each variant differs from the thesis's model in one thing only: its inputs, its targets,
its network or its training. Each is scored on the zone temperatures (degrees C):

* ``one_step_heldout``: the one-step (10-minute) error on the held-out RBC day, the check
  the notebook makes, beside ``no_change_one_step``;
* ``horizon_heldout``: the open-loop error over PEARL's planning horizon, beside ``no_change_horizon``;
* ``one_step_train``: the one-step error on the commissioning trajectory it was trained on
  (high here too: the model underfits; low here, high held out: it does not generalise);
* ``sensitivity``: the change of the ensemble-mean prediction of each comfort zone's next
  temperature per +1 C of that zone's current temperature in the input, averaged over the
  held-out starts ("no change" has 1): whether the prediction depends on its input at all;
* ``final_loss``: the training loss of the last refit on PEARL's schedule (before the extra
  passes of ``fit_to_convergence``).

``history_0``'s error windows start 2 steps earlier than the other variants' and "no
change"'s, which begin after the history h = 2 (every 6th step either way).

And the inputs themselves: the share of each input group's normalised range [-1, 1] that
the commissioning data span, and the share of held-out zone temperatures outside the range
seen in commissioning. The result is written after every (seed, variant), and a rerun
skips what is there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

#: (change to PEARL's configuration, extra epochs on all the data after commissioning)
VARIANTS: dict[str, tuple[dict, int]] = {
    "pearl": ({}, 0),  # the thesis's model and training (Appendix C)
    "epochs_x4": ({"epochs": 100}, 0),  # training: 4x the passes of every refit
    "fit_to_convergence": ({}, 1000),  # training: then 1,000 more passes over all the data
    "predict_delta": ({"predict_delta": True}, 0),  # targets: the change o_{t+1} - o_t
    "history_0": ({"history": 0}, 0),  # inputs: the current observation only
    "small_network": ({"layers": 3, "width": 64}, 0),  # network: 3 layers of 64
    "deterministic_mse": ({"probabilistic": False}, 0),  # loss: one network on MSE (MPC-DNN's)
}


def record(building, agent, steps: int):
    """Commission ``agent`` for ``steps`` steps (refit after each), then run the RBC to the
    end of the period: (commissioning observations, actions, held-out observations, actions)."""
    from thesislib.experiments.ch05_runs import rbc_holdout

    obs, info = building.reset()
    c_obs, c_act = [obs], []
    for _ in range(steps):
        a = agent.act(obs)
        obs, *_, info = building.step(a)
        agent.observe(c_obs[-1], a, obs, refit=True)
        c_obs.append(obs)
        c_act.append(a)
    h_obs, h_act = rbc_holdout(building, obs, info, np.float32)
    return np.array(c_obs, np.float32), np.array(c_act, np.float32), h_obs, h_act


def sensitivity(agent, observations: np.ndarray, actions: np.ndarray, comfort: list[int], every: int = 6) -> float:
    """Mean d(predicted next T_z) / d(current T_z) over the comfort zones z and the starts,
    from the ensemble-mean prediction with T_z raised by 1 C in the current observation."""
    import torch

    from thesislib.envs.buildings.interface import stack_history

    h = agent.cfg.history
    learned = list(agent.learned)
    out = []
    for t0 in range(h, len(actions), every):
        s = stack_history([observations[t0 - k] for k in range(h, 0, -1)] + [observations[t0]], h)
        rows = [np.r_[s, actions[t0]]]
        for z in comfort:
            x = rows[0].copy()
            x[z] += 1.0  # the current observation comes first in the stacked state
            rows.append(x)
        x = torch.as_tensor(np.array(rows, np.float32)).expand(agent.model.members, -1, -1)
        with torch.no_grad():
            mean, _ = agent.model(x)
            pred = agent.model.denormalise_y(mean).mean(0).numpy()  # rows x learned
        for i, z in enumerate(comfort):
            j = learned.index(z)
            out.append(pred[1 + i, j] - pred[0, j] + (1.0 if agent.cfg.predict_delta else 0.0))
    return float(np.mean(out))


def coverage(agent, c_obs: np.ndarray, c_act: np.ndarray, h_obs: np.ndarray, zones: list[int]) -> dict:
    """How much of the model's normalised input range the commissioning data span, by group,
    and the share of held-out zone temperatures outside the commissioning's range."""
    low, high = agent.obs_low, agent.obs_high
    span = (c_obs.max(0) - c_obs.min(0)) / (high - low)
    lo, hi = c_obs[:, zones].min(0), c_obs[:, zones].max(0)
    outside = ((h_obs[:, zones] < lo) | (h_obs[:, zones] > hi)).mean()
    return {"input_span_share_zone_t": float(span[zones].mean()),
            "input_span_share_all_obs": float(span.mean()),
            "action_span_share": float(((c_act.max(0) - c_act.min(0)) / 2).mean()),
            "zone_t_range_commissioning_c": [float(lo.min()), float(hi.max())],
            "heldout_zone_t_outside_commissioning_range": float(outside)}


def one_seed(args, seed: int, done: dict, write) -> None:
    import torch

    from thesislib.agents.pearl import fit_ensemble, persistence_error
    from thesislib.experiments.ch05_runs import VARIANTS as AGENTS
    from thesislib.experiments.ch05_runs import _agent, _building
    from thesislib.envs.buildings.interface import CONTROL_STEP_MINUTES, STEPS_PER_DAY, STEPS_PER_HOUR
    from thesislib.presets import get_preset
    from thesislib.utils import seed_everything

    pearl = get_preset(args.preset).buildings.pearl
    steps = args.hours * STEPS_PER_HOUR
    seed_everything(seed)
    torch.set_num_threads(1)
    days = -(-(steps + STEPS_PER_DAY) // STEPS_PER_DAY)
    t0 = time.perf_counter()
    with _building(args.building, days, (1, 1), seed, None) as building:
        recorder = _agent(AGENTS["pearl"] | {"system_id": args.strategy}, building,
                          dataclasses.replace(pearl, system_id_minutes=steps * CONTROL_STEP_MINUTES), seed)
        c_obs, c_act, h_obs, h_act = record(building, recorder, steps)
        zones = list(building.layout["zone_temperatures"])  # the comfort zones' temperature columns
        entry = done.setdefault(str(seed), {"variants": {}})
        entry["record_s"] = time.perf_counter() - t0
        horizon = recorder.planner.cfg.horizon
        entry["no_change_one_step"] = persistence_error(h_obs, horizon=1, dims=zones, history=pearl.history)
        entry["no_change_horizon"] = persistence_error(h_obs, horizon=horizon, dims=zones, history=pearl.history)
        entry["no_change_one_step_train"] = persistence_error(c_obs, horizon=1, dims=zones, history=pearl.history)
        entry["coverage"] = coverage(recorder, c_obs, c_act, h_obs, zones)
        write()
        for name, (change, extra) in VARIANTS.items():
            if name in entry["variants"]:
                continue
            t1 = time.perf_counter()
            # fed the recorded transitions, not exploring: the commissioning policy is never used
            agent = _agent(AGENTS["pearl"] | {"system_id": "random_walk"} | change, building, pearl, seed)
            for t in range(steps):
                agent.observe(c_obs[t], c_act[t], c_obs[t + 1], refit=True)
            if extra:
                fit_ensemble(agent.model, np.array(agent.X), np.array(agent.Y), epochs=extra,
                             batch_size=agent.cfg.minibatch, rng=agent.rng, optimizer=agent.opt,
                             deterministic=agent.deterministic)
            err = lambda o, a, hz: agent.open_loop_error(o, a, horizon=hz, dims=zones, seed=10_000 * seed)  # noqa: E731
            entry["variants"][name] = {
                "one_step_heldout": err(h_obs, h_act, 1), "horizon_heldout": err(h_obs, h_act, horizon),
                "one_step_train": err(c_obs, c_act, 1), "sensitivity": sensitivity(agent, h_obs, h_act, zones),
                "final_loss": agent.model_losses[-1] if agent.model_losses else None,
                "seconds": time.perf_counter() - t1}
            v = entry["variants"][name]
            print(f"  seed {seed} {name:>20}: one step {v['one_step_heldout']:.2f} C (no change "
                  f"{entry['no_change_one_step']:.2f}), train {v['one_step_train']:.2f}, sensitivity "
                  f"{v['sensitivity']:.2f}, {v['seconds']:.0f} s", flush=True)
            write()


def summarise(seeds: dict) -> dict:
    """Per variant, the mean and the range over seeds of every score."""
    rows = {}
    names = [n for n in VARIANTS if all(n in s["variants"] for s in seeds.values())]
    for n in names:
        rows[n] = {}
        for k in ("one_step_heldout", "horizon_heldout", "one_step_train", "sensitivity"):
            v = np.array([s["variants"][n][k] for s in seeds.values()])
            rows[n][k] = [float(v.mean()), float(v.min()), float(v.max())]
    for k in ("no_change_one_step", "no_change_horizon", "no_change_one_step_train"):
        v = np.array([s[k] for s in seeds.values()])
        rows.setdefault("no_change", {})[k] = [float(v.mean()), float(v.min()), float(v.max())]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--building", default="mixed_use")
    ap.add_argument("--strategy", default="max_variance", choices=["max_variance", "random_walk"])
    ap.add_argument("--hours", type=int, default=24)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--preset", default="default", help="whose PEARL configuration (`smoke` for tests)")
    ap.add_argument("--out", default="benchmarks/results/sysid_one_step.json")
    args = ap.parse_args(argv)
    if args.hours < 1:
        print("bench_sysid_one_step: --hours must be at least 1 (the commissioning the model is fitted on)",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    settings = {k: getattr(args, k) for k in ("building", "strategy", "hours", "preset")}
    saved = json.loads(out.read_text()) if out.exists() else {}
    if saved.get("settings") != settings:
        saved = {"settings": settings, "seeds": {}}
    saved["date"] = time.strftime("%Y-%m-%d")

    def write():
        saved["summary"] = summarise(saved["seeds"]) if saved["seeds"] else {}
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(saved, indent=1) + "\n")
        tmp.replace(out)

    for seed in range(args.seeds):
        s = saved["seeds"].get(str(seed))
        if s and all(n in s["variants"] for n in VARIANTS):
            continue
        saved["seeds"].pop(str(seed), None)  # a seed is recorded and fitted in one go
        one_seed(args, seed, saved["seeds"], write)
    write()
    print(json.dumps(saved["summary"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
