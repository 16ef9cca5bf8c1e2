"""Speed of FB with memory (Chapter 4): the update step and the per-step evaluation latency.

    .venv/bin/python benchmarks/bench_fb_memory.py [--sizes default thesis] [--memories gru transformer s4d]
        [--engines eager compiled] [--context 32] [--device cpu|cuda] [--threads 2] [--reps 3]
        [--out benchmarks/results/fb-memory-<device>.json]

For every (size, memory model) it times ``agent.update`` of ``make("fbm", ...)`` on a fixed
walker-shaped window batch (obs 24, action 6, batch 512 unless ``--batch``, context L = 32
for F/π and for B unless ``--context``), and a *straightforward* FB-M update at the same sizes in the same run: ``nn.Linear``
layers, separate twin heads, each network re-encoding its whole window for every input it
is asked about (F for the data action and again for the actor's action, π at t and again at
t+1, B once more for the task-sampling mixture), ``nn.GRU`` / ``nn.TransformerEncoderLayer``
with a causal mask / an S4d recurrence stepped in a Python loop, per-parameter Adam, a Python
loop for the gradient clamp and ``.item()`` on every metric. The ratio of the two is the
speed-up the README's target (3x at ``default`` sizes) is stated against. With
``--engines eager compiled`` the package's update is timed under both training engines
(:mod:`thesislib.agents.engine`) in the same alternation; ``--context`` sets L for F/π and
B alike (Chapter 4's ``default`` trains at 4 / 2).

FLOPs of one update (``torch.utils.flop_counter``) over the machine's measured fp32 matmul
rate give ``floor_ms``, the time the update would take at that rate.

Timing: the two implementations alternate and each keeps its fastest repetition (the
machine may be shared; the 1-minute load average before and after is stored).

Evaluation latency: one policy step of the carried-state rollout (``act_step``, 10
environments) against re-encoding the last 32 steps from zeros each step (``eval_window``)
and against re-encoding the whole history at step 1000 (what a rollout without a carried
state would have to do).

``default`` sizes: the networks the Chapter 4 notebook trains at ``default``
(``preset.partial.fb``: 64 wide, a 64-wide GRU), at the issue's L = 32 and batch 512;
``thesis``: Appendix C's (GRU 512, transformer / S4d model dimension 32, 4 heads). The
CUDA path (cuDNN's fused GRU, flash attention) runs with ``--device cuda`` when a GPU is
present. Writes JSON; prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time
from pathlib import Path

import torch
from torch import nn

from thesislib.agents import make
from thesislib.experiments.ch04 import fb_config
from thesislib.presets import FBConfig, get_preset

OBS, ACT = 24, 6  # walker
L, BATCH = 32, 512


def sizes(name: str) -> FBConfig:
    """The FB-M networks Chapter 4 trains at preset ``name`` (``thesis``: Appendix C's)."""
    base = FBConfig() if name == "thesis" else fb_config(get_preset(name))
    return dataclasses.replace(base, context_length=L, context_length_backward=L, batch_size=BATCH)


def set_context(length: int, batch: int = 512) -> None:
    """L for every network, in the package's agents and the straightforward FB-M, and the batch."""
    global L, BATCH
    L, BATCH = int(length), int(batch)


def sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def time_pair(fns: dict, device, warmup: int, reps: int) -> dict:
    """Seconds per call of each function, timed in alternation and taking the fastest
    repetition: on a shared machine the load changes during a run, and alternating keeps
    the ratio of two implementations fair while the minimum discards interrupted calls."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    best = {k: math.inf for k in fns}
    for _ in range(reps):
        for k, fn in fns.items():
            sync(device)
            t = time.perf_counter()
            fn()
            sync(device)
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def flops_of(fn) -> int:
    """FLOPs of one call, counted by ``torch.utils.flop_counter`` (matmuls and attention)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def matmul_rate(device) -> float:
    """GFLOP/s of a 512 x 1024 @ 1024 x 1024 fp32 matmul: the machine's floor for these shapes."""
    a = torch.randn(512, 1024, device=device)
    b = torch.randn(1024, 1024, device=device)
    sec = time_pair({"mm": lambda: a @ b}, device, 2, 10)["mm"]
    return 2 * 512 * 1024 * 1024 / sec / 1e9


def window_batch(n: int, W: int, device, seed: int = 0) -> dict:
    """A window batch with some windows cut by an episode start (zero-padded)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(1, n, W, OBS, generator=g)
    act = torch.rand(1, n, W, ACT, generator=g) * 2 - 1
    start = torch.randint(0, W - 1, (n,), generator=g)
    start[n // 2:] = 0  # half the windows lie wholly inside their episode
    pad = torch.arange(W)[None, :] < start[:, None]
    obs[0][pad] = 0.0
    act[0][pad] = 0.0
    act[:, :, -1] = 0.0
    prev = torch.cat([torch.zeros(1, n, 1, ACT), act[:, :, :-1]], 2)
    out = dict(seq_obs=obs, seq_action=act, seq_prev_action=prev, obs=obs[:, :, -2], next_obs=obs[:, :, -1],
               action=act[:, :, -2], discount=torch.ones(1, n))
    return {k: v.to(device) for k, v in out.items()}


# --------------------------------------------------------------------------------------
# the straightforward FB-M
# --------------------------------------------------------------------------------------
def _mlp(dims, norm=True, out_act=None):
    layers = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i == len(dims) - 2:
            break
        if i == 0 and norm:
            layers += [nn.LayerNorm(b), nn.Tanh()]
        else:
            layers.append(nn.ReLU())
    if out_act == "relu":
        layers.append(nn.ReLU())
    elif out_act == "tanh":
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class LoopS4D(nn.Module):
    """S4d as its recurrence, one Python step per token (the textbook form)."""

    def __init__(self, in_dim: int, dim: int, N: int):
        super().__init__()
        self.inp = nn.Linear(in_dim, dim)
        self.log_dt = nn.Parameter(torch.empty(dim, 1).uniform_(math.log(1e-3), math.log(1e-1)))
        self.log_a_re = nn.Parameter(torch.full((dim, N), math.log(0.5)))
        self.a_im = nn.Parameter(math.pi * torch.arange(N, dtype=torch.float32).expand(dim, N).clone())
        self.c_re = nn.Parameter(torch.randn(dim, N) * math.sqrt(0.5))
        self.c_im = nn.Parameter(torch.randn(dim, N) * math.sqrt(0.5))
        self.d = nn.Parameter(torch.randn(dim))
        self.mix = nn.Linear(dim, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x):
        u = self.inp(x)  # n x T x D
        A = torch.complex(-torch.exp(self.log_a_re), self.a_im)
        Abar = torch.exp(A * torch.exp(self.log_dt))
        Bbar = (Abar - 1) / A
        C = torch.complex(self.c_re, self.c_im)
        h = torch.zeros(u.shape[0], *A.shape, dtype=torch.complex64, device=u.device)
        ys = []
        for t in range(u.shape[1]):
            h = Abar * h + Bbar * u[:, t].unsqueeze(-1)
            ys.append(2 * (C * h).sum(-1).real + self.d * u[:, t])
        y = torch.stack(ys, 1)
        return self.norm(self.mix(nn.functional.gelu(y)) + u)


class PlainMemory(nn.Module):
    def __init__(self, kind: str, in_dim: int, cfg: FBConfig):
        super().__init__()
        embed, out = cfg.memory_embed, cfg.preprocessor_out
        self.kind = kind
        self.embed = _mlp([in_dim, embed, embed], out_act="relu")
        if kind == "gru":
            self.core, width = nn.GRU(embed, cfg.gru_hidden, batch_first=True), cfg.gru_hidden
        elif kind == "transformer":
            dim = cfg.transformer_dim
            self.inp = nn.Linear(embed, dim)
            self.core = nn.TransformerEncoderLayer(dim, cfg.transformer_heads, 4 * dim, dropout=0.0,
                                                   batch_first=True, norm_first=True)
            width = dim
        else:
            self.core, width = LoopS4D(embed, cfg.s4d_dim, cfg.s4d_state), cfg.s4d_dim
        self.post = nn.Linear(width, out)

    def forward(self, tokens):  # n x T x in -> n x out (the last step)
        h = self.embed(tokens)
        if self.kind == "gru":
            h, _ = self.core(h)
        elif self.kind == "transformer":
            T = h.shape[1]
            mask = torch.triu(torch.full((T, T), float("-inf"), device=h.device), 1)
            h = self.core(self.inp(h), src_mask=mask)
        else:
            h = self.core(h)
        return torch.relu(self.post(h[:, -1]))


class PlainFBM(nn.Module):
    """FB-M written the straightforward way (see the module docstring)."""

    def __init__(self, kind: str, cfg: FBConfig, device):
        super().__init__()
        self.cfg, d = cfg, cfg.d
        pre = cfg.preprocessor_out

        def forward_net():
            return nn.ModuleDict(dict(sa=PlainMemory(kind, OBS + ACT, cfg),
                                      sz=_mlp([OBS + d, *cfg.preprocessor_hidden, pre], out_act="relu"),
                                      h1=_mlp([2 * pre, *cfg.forward_hidden, d], norm=False),
                                      h2=_mlp([2 * pre, *cfg.forward_hidden, d], norm=False)))

        def backward_net():
            return nn.ModuleDict(dict(mem=PlainMemory(kind, OBS + ACT, cfg),
                                      net=_mlp([pre, *cfg.backward_hidden, d])))

        self.Fn, self.Ft = forward_net(), forward_net()
        self.Bn, self.Bt = backward_net(), backward_net()
        self.pi = nn.ModuleDict(dict(s=PlainMemory(kind, OBS + ACT, cfg),
                                     sz=_mlp([OBS + d, *cfg.preprocessor_hidden, pre], out_act="relu"),
                                     head=_mlp([2 * pre, *cfg.actor_hidden, ACT], norm=False, out_act="tanh")))
        self.Ft.load_state_dict(self.Fn.state_dict())
        self.Bt.load_state_dict(self.Bn.state_dict())
        self.to(device)
        self.fb_opt = torch.optim.Adam([*self.Fn.parameters(), *self.Bn.parameters()], lr=cfg.lr, foreach=False)
        self.pi_opt = torch.optim.Adam(self.pi.parameters(), lr=cfg.lr, foreach=False)

    def F(self, net, tokens, obs, z):
        h = torch.cat([net["sa"](tokens), net["sz"](torch.cat([obs, z], -1))], -1)
        return net["h1"](h), net["h2"](h)

    def B(self, net, tokens):
        return math.sqrt(self.cfg.d) * nn.functional.normalize(net["net"](net["mem"](tokens)), dim=-1)

    def actor(self, tokens, obs, z):
        return self.pi["head"](torch.cat([self.pi["s"](tokens), self.pi["sz"](torch.cat([obs, z], -1))], -1))

    def update(self, b: dict) -> dict:
        cfg = self.cfg
        so, sa, sp = b["seq_obs"][0], b["seq_action"][0], b["seq_prev_action"][0]
        n, W = so.shape[:2]
        obs, next_obs = so[:, -2], so[:, -1]
        f_tok = torch.cat([so, sa], -1)[:, W - 1 - L:W - 1]  # ends with (o_t, a_t)
        pi_now = torch.cat([so, sp], -1)[:, W - 1 - L:W - 1]
        pi_next = torch.cat([so, sp], -1)[:, W - L:]
        b_tok = pi_next
        z = math.sqrt(cfg.d) * nn.functional.normalize(torch.randn(n, cfg.d, device=so.device), dim=-1)
        with torch.no_grad():
            zb = self.B(self.Bn, b_tok[torch.randperm(n, device=so.device)])
        z = torch.where((torch.rand(n, device=so.device) < cfg.z_mix_ratio)[:, None], zb, z)
        with torch.no_grad():
            a2 = (self.actor(pi_next, next_obs, z) + (0.2 * torch.randn(n, ACT, device=so.device)).clamp(-0.3, 0.3))
            a2 = a2.clamp(-1, 1)
            t_tok = torch.cat([torch.cat([so, sa], -1)[:, W - L:W - 1], torch.cat([next_obs, a2], -1)[:, None]], 1)
            t1, t2 = self.F(self.Ft, t_tok, next_obs, z)
            tB = self.B(self.Bt, b_tok)
            tM = torch.minimum(t1 @ tB.T, t2 @ tB.T)
        f1, f2 = self.F(self.Fn, f_tok, obs, z)
        Bn = self.B(self.Bn, b_tok)
        eye = torch.eye(n, device=so.device, dtype=torch.bool)
        loss = 0.0
        for f in (f1, f2):
            M = f @ Bn.T
            diff = M - cfg.discount * tM
            loss = loss + 0.5 * (diff[~eye] ** 2).mean() - M.diag().mean()
        cov = Bn @ Bn.T
        orth = (cov[~eye] ** 2).mean() - 2 * cov.diag().mean()
        total = loss + orth
        self.fb_opt.zero_grad()
        total.backward()
        for p in [*self.Fn.parameters(), *self.Bn.parameters()]:
            if p.grad is not None:
                p.grad.clamp_(-1, 1)
        self.fb_opt.step()
        a = self.actor(pi_now, obs, z) + (0.2 * torch.randn(n, ACT, device=so.device)).clamp(-0.3, 0.3)
        a_tok = torch.cat([f_tok[:, :-1], torch.cat([obs, a], -1)[:, None]], 1)
        q1, q2 = self.F(self.Fn, a_tok, obs, z)
        pi_loss = -torch.minimum((q1 * z).sum(-1), (q2 * z).sum(-1)).mean()
        self.pi_opt.zero_grad()
        pi_loss.backward()
        self.pi_opt.step()
        with torch.no_grad():
            for tgt, src in ((self.Ft, self.Fn), (self.Bt, self.Bn)):
                for pt, ps in zip(tgt.parameters(), src.parameters()):
                    pt.mul_(1 - cfg.polyak).add_(cfg.polyak * ps)
        return {"fb_loss": loss.item(), "orth_loss": orth.item(), "actor_loss": pi_loss.item()}


# --------------------------------------------------------------------------------------
# evaluation latency
# --------------------------------------------------------------------------------------
def eval_latency(agent, device, envs: int = 10, steps: int = 20) -> dict:
    z = torch.randn(agent.S, agent.d, device=device)
    obs = torch.randn(agent.S, envs, OBS, device=device)
    out = {}
    for mode, window in (("carried_state", None), ("window_32", 32)):
        agent.cfg = dataclasses.replace(agent.cfg, eval_window=window)
        mem = agent.start_episode(envs)
        for _ in range(40):  # fill the window / warm up
            agent.act_step(obs, z, mem)
        out[f"{mode}_ms"] = time_pair({"step": lambda: agent.act_step(obs, z, mem)}, device, 2, steps)["step"] * 1e3
    agent.cfg = dataclasses.replace(agent.cfg, eval_window=None)
    history = torch.randn(agent.S, envs, 1000, OBS + ACT, device=device)

    @torch.no_grad()
    def reencode():
        y, _ = agent.actor.s(history, need_state=False, last=1)
        return agent.actor.from_embedding(y[:, :, -1], obs, agent.task_tensor(z, envs))

    out["reencode_1000_steps_ms"] = time_pair({"r": reencode}, device, 1, 3)["r"] * 1e3
    out["envs"] = envs
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", nargs="+", default=["default", "thesis"])
    ap.add_argument("--memories", nargs="+", default=["gru", "transformer", "s4d"])
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=1,
                    help="CPU threads (1 by default: on a shared 2-core machine 2 threads wait on each other)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--thesis-reps", type=int, default=1, help="repetitions at thesis sizes (slow on a CPU)")
    ap.add_argument("--no-plain", action="store_true", help="skip the straightforward FB-M")
    ap.add_argument("--engines", nargs="+", default=["eager"], choices=["eager", "compiled"],
                    help="the package's training engines to time side by side (thesislib.agents.engine)")
    ap.add_argument("--context", type=int, default=L, help="context length L of F/π and of B")
    ap.add_argument("--batch", type=int, default=BATCH, help="windows per update")
    ap.add_argument("--note", default="", help="free text stored in the JSON (e.g. that the machine was shared)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    set_context(args.context, args.batch)
    device = torch.device(args.device)
    rate = matmul_rate(device)
    print(f"matmul rate on {device}: {rate:.0f} GFLOP/s (fp32)", flush=True)
    rows = []
    for size in args.sizes:
        base = sizes(size)
        reps = args.thesis_reps if size == "thesis" and device.type == "cpu" else args.reps
        for memory in args.memories:
            cfg = dataclasses.replace(base, memory=memory)
            agents = {e: make("fbm", OBS, ACT, dataclasses.replace(cfg, engine=e), seeds=(0,), device=device)
                      for e in args.engines}
            agent = next(iter(agents.values()))
            b = window_batch(cfg.batch_size, agent.sequence_length, device)
            first_s = {}

            def updater(a):
                step = [0]

                def upd():
                    step[0] += 1
                    a.update(b, step[0])

                return upd

            fns = {}
            for e, a in agents.items():
                fns[f"thesislib-{e}"] = updater(a)
                t = time.perf_counter()
                fns[f"thesislib-{e}"]()  # the compiled engine compiles here
                first_s[e] = time.perf_counter() - t
                if a.engine != e:
                    raise SystemExit(f"{memory}: the {e} engine fell back to {a.engine} (see the warning)")
            upd = fns[f"thesislib-{args.engines[0]}"]
            if not args.no_plain:
                torch.manual_seed(0)
                plain = PlainFBM(memory, cfg, device)
                # the straightforward code reads the window's last L + 1 steps
                pb = {k: (v[:, :, -(L + 1):] if v.dim() == 4 else v) for k, v in b.items()}
                fns["straightforward"] = lambda: plain.update(pb)
            load = os.getloadavg()[0]
            sec = time_pair(fns, device, 1, reps)
            row = dict(size=size, memory=memory, context_forward=L, context_backward=L, batch=cfg.batch_size,
                       engine=args.engines[0], ms=sec[f"thesislib-{args.engines[0]}"] * 1e3, reps=reps, memory_embed=cfg.memory_embed, gru_hidden=cfg.gru_hidden,
                       transformer_dim=cfg.transformer_dim, s4d=[cfg.s4d_dim, cfg.s4d_state],
                       forward_hidden=list(cfg.forward_hidden), preprocessor_hidden=list(cfg.preprocessor_hidden),
                       load_average_1min=[round(load, 2), round(os.getloadavg()[0], 2)])
            if "compiled" in agents:
                row["compiled_ms"] = sec["thesislib-compiled"] * 1e3
                row["first_compiled_update_s"] = first_s["compiled"]
                if "eager" in agents:
                    row["eager_ms"] = sec["thesislib-eager"] * 1e3
                    row["compiled_speedup"] = row["eager_ms"] / row["compiled_ms"]
            if not args.no_plain:
                row["straightforward_ms"] = sec["straightforward"] * 1e3
                row["speedup"] = row["straightforward_ms"] / row["ms"]
                if "compiled" in agents:
                    row["compiled_speedup_vs_straightforward"] = row["straightforward_ms"] / row["compiled_ms"]
            eager_agent = agents.get("eager") or make("fbm", OBS, ACT, dataclasses.replace(cfg, engine="eager"),
                                                      seeds=(0,), device=device)
            row["gflop"] = flops_of(updater(eager_agent)) / 1e9  # counted on the eager update
            row["floor_ms"] = row["gflop"] / rate * 1e3
            row["eval"] = eval_latency(agent, device)
            rows.append(row)
            print(json.dumps(row), flush=True)
    result = {"device": str(device),
              "device_name": torch.cuda.get_device_name() if device.type == "cuda"
              else platform.processor() or platform.machine(),
              "threads": args.threads, "cpu_count": os.cpu_count(), "torch": torch.__version__,
              "matmul_gflops": rate, "obs_dim": OBS, "action_dim": ACT, "note": args.note, "updates": rows}
    out = Path(args.out or f"benchmarks/results/fb-memory-{device.type}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
