"""Time one training batch drawn by the numpy samplers against one drawn on tensors
(:class:`thesislib.data.batches.TensorBatches`), at the sizes the Chapter 3-4 runs draw.

    .venv/bin/python benchmarks/bench_batches.py [--threads 1] [--out benchmarks/results/batches-cpu.json]

A synthetic dataset of 1,000 episodes of 101 rows (walker's dimensions: 24 observations,
6 actions), sub-sampled to 100k transitions as the thesis's sets are. Cases: flat batches
with FB's future observation (gamma 0.98) at `default`'s Chapter 3 size (3 seeds, batch
128) and the bench size (batch 512); windows of 6 steps (Chapter 4's FB-M at `default`:
context 4 plus t and t+1) at batch 128. Each time is the median over ``--repeats`` batches
including the move to the agent's tensors (``torch.as_tensor`` for numpy's).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from thesislib.data.batches import TensorBatches
from thesislib.data.dataset import OfflineDataset
from thesislib.data.sequences import sample_stacked_sequences
from thesislib.training import _batch_rngs, sample_stacked


def dataset(episodes: int = 1000, T: int = 101, obs_dim: int = 24, action_dim: int = 6) -> OfflineDataset:
    rng = np.random.default_rng(0)
    rows = episodes * T
    data = OfflineDataset(observation=rng.standard_normal((rows, obs_dim)).astype(np.float32),
                          action=rng.uniform(-1, 1, (rows, action_dim)).astype(np.float32),
                          physics=np.zeros((rows, 1)), discount=np.ones(rows, np.float32),
                          episode_start=np.arange(0, rows, T), reward=rng.standard_normal(rows).astype(np.float32),
                          name="synthetic")
    return data.subsample(100_000)


def median_ms(fn, repeats: int) -> float:
    for _ in range(10):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--out", default="benchmarks/results/batches-cpu.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data, seeds = dataset(), (0, 1, 2)
    rows = []
    for name, batch, window, gamma in (("flat, future obs", 128, 0, 0.98), ("flat, future obs", 512, 0, 0.98),
                                       ("windows of 6", 128, 6, None)):
        rngs = _batch_rngs(seeds)
        if window:
            def numpy_batch():
                return {k: torch.as_tensor(v) for k, v in
                        sample_stacked_sequences(data, rngs, batch, window).items()}
        else:
            def numpy_batch():
                return {k: torch.as_tensor(v) for k, v in sample_stacked(data, rngs, batch, gamma).items()}
        tensors = TensorBatches(data, seeds, future_gamma=gamma, window=window)
        row = {"case": name, "seeds": len(seeds), "batch": batch,
               "numpy_ms": median_ms(numpy_batch, args.repeats),
               "tensor_ms": median_ms(lambda: tensors.sample(batch), args.repeats)}
        row["speedup"] = row["numpy_ms"] / row["tensor_ms"]
        rows.append(row)
        print(row, flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"device": platform.processor() or platform.machine(), "threads": args.threads,
                               "torch": torch.__version__, "cases": rows}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
