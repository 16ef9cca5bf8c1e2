"""Speed of the Chapter 3-4 agents' update step, against the machine's matmul floor.

    .venv/bin/python benchmarks/bench_agents.py [--sizes default thesis] [--methods fb vcfb ...]
        [--seeds 1 3 5] [--device cpu|cuda] [--threads 2] [--out benchmarks/results/agents-<device>.json]

For every (size, method, precision, S stacked seeds) it times ``agent.update`` on a fixed
walker-shaped batch (obs 24, action 6, batch 512 for FB-family methods), counts the
FLOPs of one update with ``torch.utils.flop_counter.FlopCounterMode`` and divides them by
the fp32 / bf16 matmul rate measured in the same run, so each figure is also a ratio to
the floor. It also times a *straightforward* FB update (``nn.Linear`` layers, separate
twin heads, a separate F pass per action-sample source, per-parameter Adam, a Python
loop for the gradient clamp, ``.item()`` on every metric) at the same sizes, which is the
reference the speed targets of the README are stated against, and the lock-step
evaluation rate (environment steps per second with one policy call per step).
Writes JSON; prints a table.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from thesislib.agents import make
from thesislib.presets import FBConfig, OfflineBaselineConfig, get_preset

OBS, ACT = 24, 6  # walker
#: the methods with a compiled training step (thesislib.agents.engine)
COMPILED = ("fb", "vcfb", "mcfb", "dvcfb", "cql", "sf_lap", "vcsf", "hilp")


def sizes(name: str) -> tuple[FBConfig, OfflineBaselineConfig]:
    """``thesis`` (Appendix C), ``ch3`` / ``ch4`` (the `default` preset's Chapter 3 / 4
    networks: 64 wide, batch 128, d = 32) or a preset's own FB networks."""
    if name == "thesis":
        return FBConfig(), OfflineBaselineConfig()
    p = get_preset("default" if name in ("ch3", "ch4") else name)
    if name == "ch3":
        return p.conservative.fb, p.conservative.offline
    if name == "ch4":
        return p.partial.fb, p.conservative.offline
    return p.fb, p.offline


def batch(S: int, n: int, device, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    out = dict(obs=torch.randn(S, n, OBS, generator=g), action=torch.rand(S, n, ACT, generator=g) * 2 - 1,
               next_obs=torch.randn(S, n, OBS, generator=g), discount=torch.ones(S, n),
               reward=torch.rand(S, n, generator=g), future_obs=torch.randn(S, n, OBS, generator=g))
    return {k: v.to(device) for k, v in out.items()}


def sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def time_it(fn, device, warmup: int, reps: int) -> float:
    for _ in range(warmup):
        fn()
    sync(device)
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    sync(device)
    return (time.perf_counter() - t) / reps


def flops_of(fn) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def matmul_rate(device, dtype) -> float:
    """GFLOP/s of a 512 x 1024 @ 1024 x 1024 matmul (the dominant shape at thesis sizes)."""
    a = torch.randn(512, 1024, device=device, dtype=dtype)
    b = torch.randn(1024, 1024, device=device, dtype=dtype)
    sec = time_it(lambda: a @ b, device, 5, 30)
    return 2 * 512 * 1024 * 1024 / sec / 1e9


# --------------------------------------------------------------------------------------
# A straightforward FB update, the reference point of the speed targets
# --------------------------------------------------------------------------------------
def _mlp(dims, norm=True, out_act=None):
    layers = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers += [nn.LayerNorm(b), nn.Tanh()] if (i == 0 and norm) else [nn.ReLU()]
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class PlainFB:
    """FB written the obvious way (for the benchmark only)."""

    def __init__(self, cfg: FBConfig, conservative: bool, device):
        d, h = cfg.d, cfg.preprocessor_out
        pre = lambda i: _mlp([i, *cfg.preprocessor_hidden, h], out_act=nn.ReLU())  # noqa: E731
        self.cfg, self.conservative, self.device = cfg, conservative, device
        self.sa, self.sz = pre(OBS + ACT).to(device), pre(OBS + d).to(device)
        self.F1 = _mlp([2 * h, *cfg.forward_hidden, d], norm=False).to(device)
        self.F2 = _mlp([2 * h, *cfg.forward_hidden, d], norm=False).to(device)
        self.B = _mlp([OBS, *cfg.backward_hidden, d]).to(device)
        self.a_s, self.a_sz = pre(OBS).to(device), pre(OBS + d).to(device)
        self.pi = _mlp([2 * h, *cfg.actor_hidden, ACT], norm=False, out_act=nn.Tanh()).to(device)
        self.fb_nets = [self.sa, self.sz, self.F1, self.F2, self.B]
        self.targets = [copy.deepcopy(n) for n in self.fb_nets]
        self.fb_opt = torch.optim.Adam([p for n in self.fb_nets for p in n.parameters()], lr=cfg.lr, foreach=False)
        self.pi_opt = torch.optim.Adam([p for n in (self.a_s, self.a_sz, self.pi) for p in n.parameters()],
                                       lr=cfg.lr, foreach=False)
        self.log_alpha = torch.zeros(1, device=device, requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=1e-4)

    def F(self, nets, s, a, z):
        sa, sz, f1, f2 = nets[:4]
        x = torch.cat([sa(torch.cat([s, a], -1)), sz(torch.cat([s, z], -1))], -1)
        return f1(x), f2(x)

    def Bn(self, net, s):
        return math.sqrt(self.cfg.d) * nn.functional.normalize(net(s), dim=-1)

    def actor(self, s, z):
        return self.pi(torch.cat([self.a_s(s), self.a_sz(torch.cat([s, z], -1))], -1))

    def update(self, b):
        cfg, d = self.cfg, self.cfg.d
        s, a, s2 = b["obs"][0], b["action"][0], b["next_obs"][0]
        n = s.shape[0]
        z = math.sqrt(d) * nn.functional.normalize(torch.randn(n, d, device=self.device), dim=-1)
        with torch.no_grad():
            zb = self.Bn(self.B, s[torch.randperm(n, device=self.device)])
            z = torch.where((torch.rand(n, 1, device=self.device) < 0.5), zb, z)
            a2 = (self.actor(s2, z) + (torch.randn(n, ACT, device=self.device) * 0.2).clamp(-0.3, 0.3)).clamp(-1, 1)
            t1, t2 = self.F(self.targets, s2, a2, z)
            tB = self.Bn(self.targets[4], s2)
            tM = torch.min(t1 @ tB.T, t2 @ tB.T)
        F1, F2 = self.F(self.fb_nets, s, a, z)
        B = self.Bn(self.B, s2)
        eye = torch.eye(n, device=self.device, dtype=torch.bool)
        loss = 0
        for Fk in (F1, F2):
            M = Fk @ B.T
            loss = loss + 0.5 * ((M - cfg.discount * tM)[~eye] ** 2).mean() - M.diag().mean()
        cov = B @ B.T
        loss = loss - 2 * cov.diag().mean() + cov[~eye].pow(2).mean()
        metrics = {"fb": loss.item()}
        if self.conservative:
            qs1, qs2 = [], []
            for src in ("unif", "pi_s", "pi_s2"):
                for _ in range(cfg.ood_action_samples):
                    if src == "unif":
                        act = torch.rand(n, ACT, device=self.device) * 2 - 1
                    else:
                        with torch.no_grad():
                            act = self.actor(s if src == "pi_s" else s2, z)
                    f1, f2 = self.F(self.fb_nets, s, act, z)
                    qs1.append((f1 * z).sum(-1))
                    qs2.append((f2 * z).sum(-1))
            pen = (torch.logsumexp(torch.stack(qs1), 0).mean() + torch.logsumexp(torch.stack(qs2), 0).mean()
                   - ((F1 * z).sum(-1) + (F2 * z).sum(-1)).mean())
            alpha = self.log_alpha.exp().clamp(0, 1e6)
            a_loss = -0.5 * alpha * (pen.detach() - cfg.conservative_budget)
            self.alpha_opt.zero_grad()
            a_loss.backward()
            self.alpha_opt.step()
            loss = loss + self.log_alpha.exp().detach() * pen
            metrics["penalty"] = pen.item()
        self.fb_opt.zero_grad()
        loss.backward()
        for net in self.fb_nets:
            for p in net.parameters():
                p.grad.data.clamp_(-1, 1)
        self.fb_opt.step()
        act = self.actor(s, z)
        f1, f2 = self.F(self.fb_nets, s, act, z)
        pi_loss = -torch.min((f1 * z).sum(-1), (f2 * z).sum(-1)).mean()
        self.pi_opt.zero_grad()
        pi_loss.backward()
        self.pi_opt.step()
        metrics["actor"] = pi_loss.item()
        with torch.no_grad():
            for t, o in zip(self.targets, self.fb_nets):
                for pt, po in zip(t.parameters(), o.parameters()):
                    pt.mul_(1 - cfg.polyak).add_(cfg.polyak * po)
        return metrics


# --------------------------------------------------------------------------------------
def eval_rate(device, episodes: int = 10, steps: int = 200) -> dict:
    """Lock-step rollouts: walker environments stepped together, one policy call per step."""
    from thesislib.evaluation import EnvBatch

    agent = make("fb", OBS, ACT, get_preset("default").fb, seeds=(0,), device=device)
    z = agent.infer_task_from_goal(np.zeros(OBS, np.float32))
    envs = EnvBatch("walker_walk", episodes)
    policy = lambda o: agent.act(torch.as_tensor(o, device=device)[None], z)[0].cpu().numpy()  # noqa: E731
    t = time.perf_counter()
    envs.rollout(policy, max_steps=steps)
    sec = time.perf_counter() - t
    t = time.perf_counter()
    envs.rollout(lambda o: np.zeros((len(o), ACT)), max_steps=steps)
    env_only = time.perf_counter() - t
    return {"env_steps_per_s": episodes * steps / sec, "env_only_steps_per_s": episodes * steps / env_only,
            "episodes_in_lock_step": episodes}


def amp_quality(device, steps: int = 1000) -> dict:
    """Does bf16 autocast change results? FB on the ring MDP (tests/fixtures/ring.py) in fp32 and
    bf16 (same seed, same batches): correlation and error of Q against exact DP."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test fixtures
    from fixtures.ring import fb_q_check, ring_dataset
    from thesislib.training import train

    cfg = FBConfig(d=8, forward_hidden=(64, 64), backward_hidden=(64, 64), preprocessor_hidden=(64,),
                   preprocessor_out=64, actor_hidden=(64,), batch_size=128, lr=1e-3, discount=0.6, polyak=0.05)
    data, out = ring_dataset(), {}
    for precision in ("fp32", "bf16"):
        agent = make("fb", data.obs_dim, 1, dataclasses.replace(cfg, amp=precision == "bf16"), device=device)
        train(agent, data, steps=steps, batch_size=cfg.batch_size)
        check = fb_q_check(agent, data, goal=3, gamma=cfg.discount)
        out[precision] = {k: check[k] for k in ("corr", "mae", "range")}
    return out


def bench_size(args, size, fb_cfg, off_cfg, rates, device) -> list[dict]:
    rows = []
    if not args.no_plain:
        for cons, name in ((False, "fb"), (True, "vcfb")):
            torch.manual_seed(0)
            plain = PlainFB(fb_cfg, cons, device)
            b = batch(1, fb_cfg.batch_size, device)
            sec = time_it(lambda: plain.update(b), device, 2, args.reps)
            fl = flops_of(lambda: plain.update(b))
            rows.append(dict(size=size, method=name, impl="straightforward", engine="eager", precision="fp32",
                             seeds=1, batch=fb_cfg.batch_size, ms=sec * 1e3, gflop=fl / 1e9,
                             floor_ms=fl / rates["fp32"] / 1e6))
            print(rows[-1], flush=True)
    for method in args.methods:
        family = "offline" if method in ("cql", "td3", "gciql") else "fb"
        engines = args.engines if method in COMPILED else ["eager"]
        for precision in args.precisions:
            for S in args.seeds:
                for engine in engines:
                    cfg = fb_cfg if family == "fb" else off_cfg
                    if precision == "bf16" and not hasattr(cfg, "amp"):
                        continue
                    if hasattr(cfg, "amp"):
                        cfg = dataclasses.replace(cfg, amp=precision == "bf16")
                    if hasattr(cfg, "engine"):
                        cfg = dataclasses.replace(cfg, engine=engine)
                    agent = make(method, OBS, ACT, cfg, seeds=tuple(range(S)), device=device)
                    b = batch(S, cfg.batch_size, device)
                    step = [0]

                    def upd():
                        step[0] += 1
                        agent.update(b, step[0])

                    t = time.perf_counter()
                    upd()  # the compiled engine compiles here
                    first = time.perf_counter() - t
                    sec = time_it(upd, device, 2, args.reps)
                    if engine == "compiled" and getattr(agent, "engine", "eager") != "compiled":
                        raise SystemExit(f"{method}: the compiled engine fell back to eager (see the warning)")
                    eager_agent = make(method, OBS, ACT, dataclasses.replace(cfg, engine="eager")
                                       if hasattr(cfg, "engine") else cfg, seeds=tuple(range(S)), device=device)
                    fl = flops_of(lambda: eager_agent.update(b, 1))  # counted on the eager update
                    rows.append(dict(size=size, method=method, impl="thesislib", engine=engine, precision=precision,
                                     seeds=S, batch=cfg.batch_size, ms=sec * 1e3, first_update_s=first,
                                     gflop=fl / 1e9, floor_ms=fl / rates[precision] / 1e6))
                    print(rows[-1], flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["default", "thesis"])
    ap.add_argument("--methods", nargs="+", default=["fb", "vcfb", "mcfb", "cql", "td3", "gciql", "sf_lap"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 3, 5])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--engines", nargs="+", default=["eager"], choices=["eager", "compiled"],
                    help="the training engines to time side by side for the methods that have both "
                         "(thesislib.agents.engine)")
    ap.add_argument("--batches", nargs="+", type=int, default=None, help="batch sizes (default: the size's own)")
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    ap.add_argument("--no-plain", action="store_true", help="skip the straightforward reference FB")
    ap.add_argument("--no-eval", action="store_true")
    ap.add_argument("--no-amp-check", action="store_true", help="skip the fp32-vs-bf16 quality check")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    rates = {"fp32": matmul_rate(device, torch.float32), "bf16": matmul_rate(device, torch.bfloat16)}
    print(f"matmul rate on {device}: fp32 {rates['fp32']:.0f} GFLOP/s, bf16 {rates['bf16']:.0f} GFLOP/s", flush=True)
    rows = []
    for size in args.sizes:
        fb_base, off_base = sizes(size)
        for n in args.batches or [fb_base.batch_size]:
            fb_cfg = dataclasses.replace(fb_base, batch_size=n)
            off_cfg = dataclasses.replace(off_base, batch_size=n)
            rows += bench_size(args, size, fb_cfg, off_cfg, rates, device)
    result = {"device": str(device), "device_name": torch.cuda.get_device_name() if device.type == "cuda"
              else platform.processor() or platform.machine(), "threads": args.threads,
              "torch": torch.__version__, "matmul_gflops": rates, "updates": rows}
    if not args.no_eval:
        result["evaluation"] = eval_rate(device)
        print(result["evaluation"], flush=True)
    if not args.no_amp_check:
        result["amp_quality"] = amp_quality(device)
        print(result["amp_quality"], flush=True)
    out = Path(args.out or f"benchmarks/results/agents-{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
