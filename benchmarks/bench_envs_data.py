"""Environment and dataset throughput (issue: environments and datasets).

    .venv/bin/python benchmarks/bench_envs_data.py [--steps 2000]

Reports, per domain: environment steps/second with random actions, relabelling
throughput (states/second), random-collection throughput (steps/second, including
writing the ExORL files), and the dataset memory per million transitions.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from thesislib import envs
from thesislib.data import OfflineDataset
from thesislib.data import collect as C
from thesislib.data import exorl
from thesislib.data.relabel import relabel

TASKS = {"walker": "walker_walk", "quadruped": "quadruped_run", "point_mass_maze": "point_mass_maze_reach_top_left",
         "cheetah": "cheetah_run", "jaco": "jaco_reach_top_left"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'domain':<16}{'env steps/s':>12}{'relabel/s':>12}{'collect/s':>12}{'MB per 1M':>12}")
    for domain, task in TASKS.items():
        env = envs.make(task, seed=0)
        spec = env.action_spec()
        rng = np.random.default_rng(0)
        env.reset()
        start = time.perf_counter()
        for _ in range(args.steps):
            if env.step(rng.uniform(spec.minimum, spec.maximum)).last():
                env.reset()
        env_sps = args.steps / (time.perf_counter() - start)
        with tempfile.TemporaryDirectory() as tmp:
            info = C.collect(task, 2, tmp, progress=False)
            data = exorl.load(domain, "random", root=tmp)
            start = time.perf_counter()
            relabel(data, task)
            relabel_sps = len(data) / (time.perf_counter() - start)
        one_m = OfflineDataset(observation=np.zeros((1_000_000, data.obs_dim)),
                               action=np.zeros((1_000_000, data.action_dim)),
                               physics=np.zeros((1_000_000, data.physics.shape[1])),
                               discount=np.ones(1_000_000), reward=np.zeros(1_000_000),
                               episode_start=np.arange(0, 1_000_000, 1001))
        print(f"{domain:<16}{env_sps:>12.0f}{relabel_sps:>12.0f}{info['steps_per_second']:>12.0f}"
              f"{one_m.nbytes() / 2**20:>12.0f}")


if __name__ == "__main__":
    main()
