"""Memory models of FB with memory (Chapter 4, Eq. "generalised memory model";
Appendix C, "Forward Backward Representations With Memory").

A memory model compresses a trajectory of (observation, action) tokens into a hidden
state, ``h_t = f(tau_t^L, h_{t-L-1})``. Every model here has one small interface,
with a leading seed dimension like every other network of the package
(:mod:`.networks`)::

    y, state = core(x, state=None)      # x: S x n x T x in  ->  y: S x n x T x out
    state = core.zero_state(S, n)       # what "initialised to zero" means for the model

``state=None`` starts from the zero state (training windows, Chapter 4: "the first
hidden state in a sequence is always initialized to zero"); passing the returned state
back in with the next tokens continues the sequence, so a rollout can step one token at
a time and carry the state through the whole episode (Appendix C, "Context Lengths").
Every model is causal: output ``t`` depends on tokens ``<= t`` only (tested).

============  ==============================================================  ==================
name          model                                                           hidden state
============  ==============================================================  ==================
``gru``       :class:`torch.nn.GRU` per seed (cuDNN's fused kernel on CUDA)   ``hidden``
``transformer`` causal multi-head self-attention                              key/value cache:
              (:func:`torch.nn.functional.scaled_dot_product_attention`,      ``L x dim`` per
              ``is_causal``: flash attention on CUDA), pre-LayerNorm blocks,   layer (32 x 32 =
              no positional encoding (the causal mask orders the tokens)       1024 at L = 32)
``s4d``       diagonal S4 (Gu et al. 2022, S4D-Lin initialisation, ZOH),       ``dim x N``
              computed as a causal convolution over the window, and as the     (32 x 32 = 1024)
              linear recurrence when a state is carried
``stack``     frame stacking (FB-stack, Mnih et al. 2015): the ``k`` most      the last ``k-1``
              recent tokens concatenated                                      tokens
============  ==============================================================  ==================

:class:`MemoryEncoder` wraps a core the way Appendix C and SPEC describe FB-M's memory:
``Linear -> LayerNorm -> Tanh -> Linear -> ReLU`` token embedding, the core over the
window, then ``Linear -> ReLU`` to the preprocessor width (for ``stack`` the tokens are
stacked first and the MLP reads the stack).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import nn

from .networks import Generators, StackedLayerNorm, StackedLinear, StackedMLP


@dataclass(frozen=True)
class MemoryModelConfig:
    """FB-M's memory models and FB-stack (Chapter 4; Appendix C "FB With Memory", "Context Lengths")."""

    memory: str = "gru"
    """FB-M's memory model: "gru", "transformer" or "s4d". Only agent ``fbm`` reads it:
    ``fb`` is always memory-free and ``fb_stack`` always stacks frames."""
    memory_route: str = "all"
    """Which networks get memory: "all", "b_only" or "f_pi_only" (Fig. chapter4/memory-models)."""
    memory_embed: int = 512
    """Width of the linear embedding through which every memory model (GRU, transformer,
    S4d) reads its (observation, action) inputs."""
    gru_hidden: int = 512
    """Hidden units of FB-M's GRU (the thesis: 512); ``memory_state_size`` overrides it in
    the memory-model comparison."""
    memory_layers: int = 1
    """Layers of the GRU / transformer / S4d memory core."""
    context_length: int = 32
    """L of F and π (the thesis: 32, Chapter 4 "Implementation" and Table "Hyperparameters")."""
    context_length_backward: int = 32
    """L of B: the thesis's L = 32 for every memory model (its text and table; the
    reference's README suggests 8 for B). Smaller presets shrink both, with the reason stated."""
    transformer_heads: int = 4
    """Attention heads of the transformer memory."""
    transformer_dim: int = 32
    """Model width of the transformer memory."""
    s4d_dim: int = 32
    """S4d model dimension (Table "Hyperparameters for FB and USF": 32)."""
    s4d_state: int = 32
    """S4d states per channel (32 x 32 = 1024 numbers of hidden state)."""
    memory_state_size: int | None = None
    """Equal hidden-state size for the memory-model comparison (the thesis: 32**2 = 1024):
    the GRU's width and S4d's dim x states; None: ``gru_hidden`` and ``s4d_state``."""
    stack_frames: int = 4
    """FB-stack: the most recent (observation, action) pairs stacked (Mnih et al. 2015)."""
    eval_window: int | None = None
    """None: the actor's hidden state is carried through the episode from zeros (the
    thesis); an int w: the last w steps are re-encoded from zeros at every step."""

MEMORY_MODELS = ("gru", "transformer", "s4d", "stack")

State = tuple[torch.Tensor, ...]


def _uniform(shape, bound: float, g: torch.Generator, device) -> torch.Tensor:
    """Uniform in ``+-bound`` drawn on the generator's device, then moved (same numbers whatever S is)."""
    return ((torch.rand(shape, generator=g, device=g.device) * 2 - 1) * bound).to(device)


# --------------------------------------------------------------------------------------
# GRU
# --------------------------------------------------------------------------------------
class StackedGRU(nn.Module):
    """One :class:`torch.nn.GRU` per seed (so CUDA runs cuDNN's fused GRU), initialised
    like PyTorch's GRU (uniform in ``+-1/sqrt(hidden)``) from that seed's generator.

    State: ``(h,)`` with ``h`` of shape ``S x n x layers x hidden`` (zeros initially).
    """

    def __init__(self, in_dim: int, hidden: int, gens: Generators, *, layers: int = 1, device=None):
        super().__init__()
        self.in_dim, self.hidden, self.layers = in_dim, hidden, layers
        self.out_dim = hidden
        self.grus = nn.ModuleList(nn.GRU(in_dim, hidden, num_layers=layers, batch_first=True, device=device)
                                  for _ in gens)
        bound = 1.0 / math.sqrt(hidden)
        with torch.no_grad():
            for gru, g in zip(self.grus, gens):
                for p in gru.parameters():
                    p.copy_(_uniform(p.shape, bound, g, p.device))

    @property
    def state_size(self) -> int:
        return self.layers * self.hidden

    def zero_state(self, S: int, n: int) -> State:
        w = self.grus[0].weight_hh_l0
        return (torch.zeros(S, n, self.layers, self.hidden, device=w.device, dtype=w.dtype),)

    def forward(self, x: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        S, n, T, _ = x.shape
        if T == 0:
            return x.new_zeros(S, n, 0, self.hidden), state if state is not None else self.zero_state(S, n)
        if unrolled_gru():
            return self.unrolled(x, state)
        ys, hs = [], []
        for k, gru in enumerate(self.grus):
            h0 = None if state is None else state[0][k].transpose(0, 1).contiguous()
            y, h = gru(x[k], h0)  # n x T x H, layers x n x H
            ys.append(y)
            hs.append(h.transpose(0, 1))
        return torch.stack(ys), (torch.stack(hs),)

    def unrolled(self, x: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        """:meth:`forward` written out step by step, the seeds' weights stacked, as
        :class:`torch.nn.GRU` defines its update (with ``*`` element-wise)::

            r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
            u = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
            c = tanh(W_in x + b_in + r * (W_hn h + b_hn))
            h = (1 - u) * c + u * h

        The compiled engine (:mod:`.engine`) runs this form, which a compiler can fuse
        across the (short) window; the eager engine runs ``nn.GRU``'s own kernel. The two
        agree to rounding (tested)."""
        S, n, T, _ = x.shape
        H = self.hidden
        h_all = self.zero_state(S, n)[0].to(x.dtype) if state is None else state[0]  # S x n x layers x H
        seq, last = x, []
        for layer in range(self.layers):
            w_ih = torch.stack([getattr(g, f"weight_ih_l{layer}") for g in self.grus])  # S x 3H x in
            w_hh = torch.stack([getattr(g, f"weight_hh_l{layer}") for g in self.grus])  # S x 3H x H
            b_ih = torch.stack([getattr(g, f"bias_ih_l{layer}") for g in self.grus]).unsqueeze(1)  # S x 1 x 3H
            b_hh = torch.stack([getattr(g, f"bias_hh_l{layer}") for g in self.grus]).unsqueeze(1)
            gi = torch.baddbmm(b_ih, seq.reshape(S, n * T, -1), w_ih.transpose(1, 2)).reshape(S, n, T, 3 * H)
            h = h_all[:, :, layer]
            ys = []
            for t in range(T):
                gh = torch.baddbmm(b_hh, h, w_hh.transpose(1, 2))  # S x n x 3H
                i_r, i_u, i_c = gi[:, :, t].chunk(3, -1)
                h_r, h_u, h_c = gh.chunk(3, -1)
                r = torch.sigmoid(i_r + h_r)
                u = torch.sigmoid(i_u + h_u)
                c = torch.tanh(i_c + r * h_c)
                h = torch.lerp(c, h, u)  # (1 - u) c + u h
                ys.append(h)
            seq = torch.stack(ys, 2)
            last.append(h)
        return seq, (torch.stack(last, 2),)


#: set inside :func:`unroll_gru`
_UNROLL = {"on": False}


def unrolled_gru() -> bool:
    """Whether :class:`StackedGRU` runs :meth:`~StackedGRU.unrolled`: while a compiler
    traces (``nn.GRU``'s fused CPU kernel is opaque to it) or inside :func:`unroll_gru`
    (the engine's pure step run uncompiled), never in the eager engine."""
    return _UNROLL["on"] or torch.compiler.is_compiling()


@contextlib.contextmanager
def unroll_gru():
    """Run every :class:`StackedGRU` in its unrolled form within the block."""
    before, _UNROLL["on"] = _UNROLL["on"], True
    try:
        yield
    finally:
        _UNROLL["on"] = before


# --------------------------------------------------------------------------------------
# Causal transformer
# --------------------------------------------------------------------------------------
class _Block(nn.Module):
    def __init__(self, dim: int, heads: int, gens: Generators, device):
        super().__init__()
        S = len(gens)
        self.heads = heads
        self.ln1 = StackedLayerNorm(dim, S, device)
        self.qkv = StackedLinear(dim, 3 * dim, gens, device)
        self.proj = StackedLinear(dim, dim, gens, device)
        self.ln2 = StackedLayerNorm(dim, S, device)
        self.ff1 = StackedLinear(dim, 4 * dim, gens, device)
        self.ff2 = StackedLinear(4 * dim, dim, gens, device)

    def forward(self, h: torch.Tensor, cache: tuple[torch.Tensor, torch.Tensor] | None, queries: int | None = None):
        """``queries``: compute the outputs of the last ``queries`` positions only (every
        position still contributes its key and value); None: all of them."""
        S, n, T, dim = h.shape
        q, k, v = self.qkv(self.ln1(h)).chunk(3, -1)  # S x n x T x dim
        if cache is not None and cache[0].shape[2] > 0:
            k, v = torch.cat([cache[0], k], 2), torch.cat([cache[1], v], 2)
        if queries is not None:
            q, h, T = q[:, :, T - queries:], h[:, :, T - queries:], queries
            if T == 0:
                return h, (k, v)
        P = k.shape[2] - T  # keys before the first query
        H, dh = self.heads, dim // self.heads
        split = lambda t: t.reshape(S * n, t.shape[2], H, dh).transpose(1, 2)  # noqa: E731
        if P == 0:
            att = nnf.scaled_dot_product_attention(split(q), split(k), split(v), is_causal=True)
        elif T == 1:  # one query attends to every key before it and to its own
            att = nnf.scaled_dot_product_attention(split(q), split(k), split(v))
        else:  # bottom-right aligned causal mask
            allowed = torch.ones(T, P + T, dtype=torch.bool, device=h.device).tril(P)
            att = nnf.scaled_dot_product_attention(split(q), split(k), split(v), attn_mask=allowed)
        att = att.transpose(1, 2).reshape(S, n, T, dim)
        h = h + self.proj(att)
        h = h + self.ff2(torch.relu(self.ff1(self.ln2(h))))
        return h, (k, v)


class CausalTransformer(nn.Module):
    """Pre-LayerNorm causal transformer over the window (Appendix C: model dim 32, 4 heads).

    State: the key/value cache of every layer, ``(k_1, v_1, k_2, v_2, ...)`` each
    ``S x n x T_seen x dim``; the zero state is the empty cache. With the whole cache
    carried, stepping token by token equals attending over the whole history at once.
    """

    def __init__(self, in_dim: int, dim: int, heads: int, gens: Generators, *, layers: int = 1, device=None):
        super().__init__()
        if dim % heads:
            raise ValueError(f"transformer dim {dim} is not divisible by {heads} heads")
        self.dim, self.layers, self.out_dim = dim, layers, dim
        self.inp = StackedLinear(in_dim, dim, gens, device)
        self.blocks = nn.ModuleList(_Block(dim, heads, gens, device) for _ in range(layers))
        self.ln = StackedLayerNorm(dim, len(gens), device)

    def state_size(self, length: int) -> int:
        """Numbers per token of key cache the last layer attends over, at context ``length``."""
        return length * self.dim

    def zero_state(self, S: int, n: int) -> State:
        w = self.inp.weight
        empty = torch.zeros(S, n, 0, self.dim, device=w.device, dtype=w.dtype)
        return tuple(empty for _ in range(2 * self.layers))

    def forward(self, x: torch.Tensor, state: State | None = None,
                last: int | None = None) -> tuple[torch.Tensor, State]:
        """``last``: only the last block's outputs at the last ``last`` positions are
        computed (0: only the key/value cache, e.g. F's prefix); None: every position."""
        S, n, T, _ = x.shape
        if T == 0:
            return x.new_zeros(S, n, 0, self.dim), state if state is not None else self.zero_state(S, n)
        h = self.inp(x)
        new: list[torch.Tensor] = []
        for i, block in enumerate(self.blocks):
            cache = None if state is None else (state[2 * i], state[2 * i + 1])
            h, kv = block(h, cache, last if i == len(self.blocks) - 1 else None)
            new.extend(kv)
        return self.ln(h), tuple(new)


# --------------------------------------------------------------------------------------
# Diagonal S4 (S4d)
# --------------------------------------------------------------------------------------
class _S4DLayer(nn.Module):
    """One S4D layer: per channel ``x_k = Abar x_{k-1} + Bbar u_k``, ``y_k = 2 Re(C x_k) + D u_k``
    with diagonal complex ``A`` (S4D-Lin: ``A_n = -1/2 + i pi n``), ``B = 1``, zero-order-hold
    discretisation with a learned step ``dt`` (log-uniform in [1e-3, 1e-1]); then GELU, a
    channel-mixing linear map, a residual and LayerNorm."""

    def __init__(self, dim: int, N: int, gens: Generators, device):
        super().__init__()
        S = len(gens)
        self.dim, self.N = dim, N
        log_dt = torch.empty(S, dim, 1, device=device)
        c_re = torch.empty(S, dim, N, device=device)
        c_im = torch.empty(S, dim, N, device=device)
        d = torch.empty(S, dim, device=device)
        for k, g in enumerate(gens):
            u = torch.rand(dim, 1, generator=g, device=g.device)
            log_dt[k] = (math.log(1e-3) + u * (math.log(1e-1) - math.log(1e-3))).to(device)
            c_re[k] = (torch.randn(dim, N, generator=g, device=g.device) * math.sqrt(0.5)).to(device)
            c_im[k] = (torch.randn(dim, N, generator=g, device=g.device) * math.sqrt(0.5)).to(device)
            d[k] = torch.randn(dim, generator=g, device=g.device).to(device)
        self.log_dt = nn.Parameter(log_dt)
        self.log_a_re = nn.Parameter(torch.full((S, dim, N), math.log(0.5), device=device))
        self.a_im = nn.Parameter((math.pi * torch.arange(N, dtype=torch.float32, device=device)).expand(S, dim, N)
                                 .clone())
        self.c_re, self.c_im, self.d = nn.Parameter(c_re), nn.Parameter(c_im), nn.Parameter(d)
        self.mix = StackedLinear(dim, dim, gens, device)
        self.norm = StackedLayerNorm(dim, S, device)

    def _discrete(self):
        """``(dt A, Abar, Bbar, C)`` of the zero-order-hold discretisation (``B = 1``)."""
        A = torch.complex(-torch.exp(self.log_a_re), self.a_im)  # S x D x N
        dtA = A * torch.exp(self.log_dt)
        Abar = torch.exp(dtA)
        return dtA, Abar, (Abar - 1) / A, torch.complex(self.c_re, self.c_im)

    def forward(self, u: torch.Tensor, state: torch.Tensor | None, need_state: bool):
        S, n, T, D = u.shape
        dtA, Abar, Bbar, C = self._discrete()
        pos = torch.arange(T, device=u.device, dtype=torch.float32)
        powers = torch.exp(dtA.unsqueeze(-1) * pos)  # S x D x N x T: Abar^l
        K = 2 * torch.einsum("sdm,sdml->sdl", C * Bbar, powers).real  # the convolution kernel, S x D x T
        # causal convolution as a Toeplitz matmul over the (short) window
        lag = pos.long().unsqueeze(1) - pos.long().unsqueeze(0)  # t - j
        Kt = torch.where(lag >= 0, K[..., lag.clamp(min=0)], K.new_zeros(()))  # S x D x T x T
        y = torch.einsum("sdtj,sbjd->sbtd", Kt, u) + u * self.d.unsqueeze(1).unsqueeze(1)
        if state is not None:  # the carried state's contribution: 2 Re(C Abar^{t+1} x0)
            decay = C.unsqueeze(-1) * powers * Abar.unsqueeze(-1)  # S x D x N x T
            y = y + 2 * torch.einsum("sdmt,sbdm->sbtd", decay, state).real
        new = None
        if need_state:  # x_T = Abar^T x0 + sum_j Abar^{T-1-j} Bbar u_j
            rev = torch.flip(powers, [-1]) * Bbar.unsqueeze(-1)  # Abar^{T-1-j} Bbar
            new = torch.einsum("sdmj,sbjd->sbdm", rev, u.to(rev.dtype))
            if state is not None:
                new = new + state * (Abar ** T).unsqueeze(1)
        out = self.mix(nnf.gelu(y))
        return self.norm(out + u), new


class S4D(nn.Module):
    """Stacked S4D layers (Appendix C: model dim 32) after a linear input map.

    State: ``(x_1, x_2, ...)``, one complex ``S x n x dim x N`` tensor per layer (zeros
    initially); ``dim x N`` = 32 x 32 = 1024 numbers at the thesis's sizes.
    """

    def __init__(self, in_dim: int, dim: int, N: int, gens: Generators, *, layers: int = 1, device=None):
        super().__init__()
        self.dim, self.N, self.layers, self.out_dim = dim, N, layers, dim
        self.inp = StackedLinear(in_dim, dim, gens, device)
        self.ssm = nn.ModuleList(_S4DLayer(dim, N, gens, device) for _ in range(layers))

    @property
    def state_size(self) -> int:
        return self.layers * self.dim * self.N

    def zero_state(self, S: int, n: int) -> State:
        dev = self.inp.weight.device
        return tuple(torch.zeros(S, n, self.dim, self.N, dtype=torch.complex64, device=dev)
                     for _ in range(self.layers))

    def forward(self, x: torch.Tensor, state: State | None = None, need_state: bool = True):
        S, n, T, _ = x.shape
        if T == 0:
            return x.new_zeros(S, n, 0, self.dim), state if state is not None else self.zero_state(S, n)
        h = self.inp(x)
        new = []
        for i, layer in enumerate(self.ssm):
            h, s = layer(h, None if state is None else state[i], need_state)
            new.append(s)
        return h, tuple(new) if need_state else ()


# --------------------------------------------------------------------------------------
# Frame stacking (FB-stack)
# --------------------------------------------------------------------------------------
class FrameStack(nn.Module):
    """Output ``t`` is the concatenation of tokens ``t-k+1, ..., t`` (zeros before the
    first). State: the last ``k - 1`` tokens, ``S x n x (k-1) x in`` (zeros initially)."""

    def __init__(self, in_dim: int, k: int):
        super().__init__()
        self.in_dim, self.k, self.out_dim = in_dim, k, k * in_dim
        self.register_buffer("_anchor", torch.zeros(()), persistent=False)

    @property
    def state_size(self) -> int:
        return (self.k - 1) * self.in_dim

    def zero_state(self, S: int, n: int) -> State:
        return (torch.zeros(S, n, self.k - 1, self.in_dim, device=self._anchor.device),)

    def forward(self, x: torch.Tensor, state: State | None = None) -> tuple[torch.Tensor, State]:
        S, n, T, D = x.shape
        prev = self.zero_state(S, n)[0].to(x.dtype) if state is None else state[0]
        xx = torch.cat([prev, x], 2)  # S x n x (k-1+T) x D
        y = xx.unfold(2, self.k, 1)  # S x n x T x D x k
        y = y.transpose(-1, -2).reshape(S, n, T, self.k * D)
        return y, (xx[:, :, xx.shape[2] - (self.k - 1):],)


# --------------------------------------------------------------------------------------
# The memory encoder of one network
# --------------------------------------------------------------------------------------
class MemoryEncoder(nn.Module):
    """Token embedding -> memory core -> ``Linear + ReLU`` (Appendix C, FB with memory).

    ``kind`` is one of :data:`MEMORY_MODELS`; ``embed`` is the embedding width (512 in
    the thesis), ``out_dim`` the preprocessor width the network's head reads.
    Sizes: ``gru_hidden`` (GRU), ``dim``/``heads`` (transformer), ``dim``/``N`` (S4d),
    ``stack`` (frames stacked).
    """

    def __init__(self, kind: str, in_dim: int, out_dim: int, gens: Generators, *, embed: int = 512,
                 gru_hidden: int = 512, dim: int = 32, heads: int = 4, N: int = 32, layers: int = 1,
                 stack: int = 4, device=None):
        super().__init__()
        if kind not in MEMORY_MODELS:
            raise ValueError(f"unknown memory model {kind!r}; choose from {MEMORY_MODELS}")
        self.kind, self.out_dim = kind, out_dim
        if kind == "stack":
            self.core = FrameStack(in_dim, stack)
            self.embed = StackedMLP(stack * in_dim, (embed,), out_dim, gens, input_norm=True,
                                    output_activation="relu", device=device)
            self.post = None
            return
        self.embed = StackedMLP(in_dim, (embed,), embed, gens, input_norm=True, output_activation="relu",
                                device=device)
        if kind == "gru":
            self.core = StackedGRU(embed, gru_hidden, gens, layers=layers, device=device)
        elif kind == "transformer":
            self.core = CausalTransformer(embed, dim, heads, gens, layers=layers, device=device)
        else:
            self.core = S4D(embed, dim, N, gens, layers=layers, device=device)
        self.post = StackedLinear(self.core.out_dim, out_dim, gens, device)

    def zero_state(self, S: int, n: int) -> State:
        return self.core.zero_state(S, n)

    def forward(self, tokens: torch.Tensor, state: State | None = None, need_state: bool = True,
                last: int | None = None) -> tuple[torch.Tensor, State]:
        """``tokens`` ``S x n x T x in`` -> ``(S x n x T' x out_dim, state after T)``.

        ``last``: only the outputs of the last ``last`` positions are computed (``T' =
        last``; 0 when only the state is wanted, e.g. F's prefix); None: all ``T``."""
        keep = (lambda y: y) if last is None else (lambda y: y[:, :, y.shape[2] - last:])
        if self.kind == "stack":
            y, new = self.core(tokens, state)
            return self.embed(keep(y)), new
        h = self.embed(tokens)
        if self.kind == "s4d":
            y, new = self.core(h, state, need_state)
        elif self.kind == "transformer":  # the last block computes only the positions asked for
            y, new = self.core(h, state, last)
        else:
            y, new = self.core(h, state)
        return torch.relu(self.post(keep(y))), new


def encoder_for(kind: str, in_dim: int, cfg, gens: Generators, device, *, context: int) -> MemoryEncoder:
    """The :class:`MemoryEncoder` an FB network gets from an :class:`~thesislib.agents.FBConfig`.

    ``cfg.memory_state_size`` (e.g. 32**2 = 1024) gives every model the same hidden-state
    size, as the thesis's memory-model comparison does: the GRU's hidden width, and
    ``N = size / dim`` states per S4d channel; a transformer's state is its key cache,
    ``context x transformer_dim`` (32 x 32 at the thesis's sizes).
    """
    size = getattr(cfg, "memory_state_size", None)
    embed, gru_hidden = int(cfg.memory_embed), int(cfg.gru_hidden)
    N = int(cfg.s4d_state)
    if size:
        gru_hidden = int(size)
        N = max(1, int(size) // int(cfg.s4d_dim))
    dim = int(cfg.transformer_dim if kind == "transformer" else cfg.s4d_dim)
    return MemoryEncoder(kind, in_dim, int(cfg.preprocessor_out), gens, embed=embed, gru_hidden=gru_hidden,
                         dim=dim, heads=int(cfg.transformer_heads), N=N, layers=int(cfg.memory_layers),
                         stack=int(context), device=device)


def state_size(encoder: MemoryEncoder, context: int) -> int:
    """Hidden-state numbers per sequence of ``encoder``'s memory at context ``context``."""
    core = encoder.core
    return core.state_size(context) if isinstance(core, CausalTransformer) else core.state_size


__all__ = ["MEMORY_MODELS", "MemoryEncoder", "StackedGRU", "CausalTransformer", "S4D", "FrameStack",
           "encoder_for", "state_size"]

