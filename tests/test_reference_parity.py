"""benchmarks/bench_reference_parity.py: without the thesis's code it says what it needs and
exits 2; with a stand-in written here (the constructor, ``update``, ``encoder``, ``actor``
and ``infer_z`` the real FB/CFB agents expose) both sides train and are scored by the same
evaluator, on maze data the package's own code writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "bench_reference_parity.py"

STAND_IN = {
    "agents/__init__.py": "",
    "agents/fb/__init__.py": "",
    "agents/cfb/__init__.py": "",
    "agents/base.py": '''
import dataclasses, typing
import torch

@dataclasses.dataclass
class Batch:
    observations: torch.Tensor
    next_observations: torch.Tensor
    discounts: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    not_dones: torch.Tensor
''',
    "agents/fb/agent.py": '''
import math
import torch

class FB:
    """A linear stand-in with the reference FB's interface (not its method)."""
    def __init__(self, observation_length, action_length, z_dimension, critic_learning_rate, std_dev_schedule,
                 discount, name="fb", **kw):
        self.kw, self.d, self.std_dev_schedule, self.updates = kw, z_dimension, std_dev_schedule, 0
        self.encoder = torch.nn.Identity()
        self.B = torch.nn.Linear(observation_length, z_dimension)
        self.pi = torch.nn.Linear(observation_length + z_dimension, action_length)
        self.opt = torch.optim.SGD([*self.B.parameters(), *self.pi.parameters()], lr=critic_learning_rate)
        assert 0 < discount < 1

    def actor(self, h, z, std, sample=False):
        return torch.tanh(self.pi(torch.cat([h, z], -1))), None

    def infer_z(self, observations, rewards=None):
        with torch.no_grad():
            z = self.B(observations)
            if rewards is not None:
                z = rewards.T @ z / rewards.shape[0]
        return (math.sqrt(self.d) * torch.nn.functional.normalize(z, dim=1)).squeeze().numpy()

    def update(self, batch, step):
        assert batch.discounts.shape == (len(batch.observations), 1) and float(batch.discounts.max()) < 1
        loss = ((self.B(batch.next_observations) - self.B(batch.observations)) ** 2).mean()
        self.opt.zero_grad(); loss.backward(); self.opt.step(); self.updates += 1
        return {"loss": float(loss)}
''',
    "agents/cfb/agent.py": '''
from agents.fb.agent import FB

class CFB(FB):
    def __init__(self, total_action_samples, ood_action_weight, alpha, target_conservative_penalty, vcfb, mcfb,
                 lagrange=False, **kw):
        assert vcfb != mcfb and total_action_samples % 3 == 0
        super().__init__(name="VCFB", **kw)
''',
}


def _run(env, *args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=600)


def test_without_the_reference_it_says_what_it_needs(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "THESISLIB_REFERENCE_ZSRL"}
    r = _run(env, "--root", str(tmp_path))
    assert r.returncode == 2 and "THESISLIB_REFERENCE_ZSRL" in r.stderr and "zero-shot-rl" in r.stderr
    r = _run(env | {"THESISLIB_REFERENCE_ZSRL": str(tmp_path)}, "--root", str(tmp_path))
    assert r.returncode == 2 and "not a zero-shot-rl work tree" in r.stderr


def test_both_sides_train_and_are_scored_alike(tmp_path):
    from thesislib.data.uniform_maze import collect_uniform_maze

    ref = tmp_path / "zsrl"
    for name, text in STAND_IN.items():
        (ref / name).parent.mkdir(parents=True, exist_ok=True)
        (ref / name).write_text(text)
    collect_uniform_maze(tmp_path / "data", episodes=6, steps=50)
    (tmp_path / "data" / "point_mass_maze" / "uniform").rename(tmp_path / "data" / "point_mass_maze" / "rnd")
    out = tmp_path / "out"
    env = dict(os.environ, THESISLIB_REFERENCE_ZSRL=str(ref), OMP_NUM_THREADS="1")
    r = _run(env, "--root", str(tmp_path / "data"), "--config", "tiny", "--updates", "6", "--eval-every", "3",
             "--seeds", "2", "--episodes", "1", "--max-episode-steps", "10", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["methods"]) == {"fb", "vcfb"} and summary["transitions"] == 6 * 50
    for m in ("fb", "vcfb"):
        ref_c, pkg_c = (json.loads((out / f"{side}-{m}.json").read_text()) for side in ("reference", "package"))
        assert ref_c["eval_steps"] == pkg_c["eval_steps"] == [3, 6]
        assert np.asarray(ref_c["scores"]).shape == np.asarray(pkg_c["scores"]).shape == (2, 2, 4)
        spread = summary["methods"][m]["within_reference_spread"]
        assert [s["step"] for s in spread] == [3, 6] and all(len(s["inside"]) == 4 for s in spread)
        assert summary["methods"][m]["reference_ms_per_update_all_seeds"] > 0
