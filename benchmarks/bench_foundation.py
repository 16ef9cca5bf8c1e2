"""Overheads of the foundation: results cache and executors.

    .venv/bin/python benchmarks/bench_foundation.py [--runs 8]

Prints, in numbers: time to store and to re-read a cached result, the local process
pool's start-up + per-run overhead against in-process execution, and the speed-up of
the pool on CPU-bound toy runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from thesislib.results import RunStore
from thesislib.sweep import RunSpec, run_grid
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test fixtures
from fixtures.toy import ToyConfig, counting_run, square_run  # noqa: E402


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(tmp)
        t_store, _ = timed(lambda: [store.run(square_run, ToyConfig(x=i)) for i in range(50)])
        t_load, _ = timed(lambda: [store.run(square_run, ToyConfig(x=i)) for i in range(50)])
        print(f"cache: store {1e3 * t_store / 50:.2f} ms/run, hit {1e3 * t_load / 50:.2f} ms/run")
        t_ckpt, _ = timed(lambda: store.run(counting_run, ToyConfig(steps=100)))
        print(f"checkpointing: {1e3 * t_ckpt / 100:.2f} ms per atomic checkpoint (small state)")

        specs = [RunSpec(square_run, ToyConfig(x=i, sleep=0.5, seed=1)) for i in range(args.runs)]
        t_serial, _ = timed(lambda: run_grid(specs, executor="serial", store=f"{tmp}/s", progress=False))
        t_local, _ = timed(lambda: run_grid(specs, executor="local", store=f"{tmp}/l", progress=False))
        print(f"{args.runs} runs of 0.5 s: serial {t_serial:.2f} s, local pool {t_local:.2f} s "
              f"(pool overhead {t_local - t_serial / 2:.2f} s over the ideal 2-core time)")
        t_cached, _ = timed(lambda: run_grid(specs, executor="local", store=f"{tmp}/l", progress=False))
        print(f"same sweep again, all cached: {1e3 * t_cached:.1f} ms")


if __name__ == "__main__":
    main()
