"""The thesis's equations as pure functions of tensors.

Each function takes tensors and returns the loss; leading dimensions (the training-seed
dimension of :mod:`thesislib.agents.networks`) are kept, so a stacked model gets one
value per seed, and the agent sums them before ``backward`` (seeds never mix). The
docstrings name the equation of ``../shared/thesis.tex`` each one implements.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as nnf


def _offdiag_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean over the off-diagonal entries of the last two (square) dimensions."""
    n = x.shape[-1]
    eye = torch.eye(n, dtype=torch.bool, device=x.device)
    return x.masked_fill(eye, 0.0).sum(dim=(-2, -1)) / (n * (n - 1))


def _diag_mean(x: torch.Tensor) -> torch.Tensor:
    return torch.diagonal(x, dim1=-2, dim2=-1).mean(-1)


# --------------------------------------------------------------------------------------
# Forward-backward representations (Chapter 3 preliminaries, Appendix C)
# --------------------------------------------------------------------------------------
def fb_measure_loss(M: torch.Tensor, M_target: torch.Tensor, discount: torch.Tensor) -> torch.Tensor:
    """The FB TD loss, Eq. (FB loss), in its batch-matrix form.

    ``M[i, j] = F(s_i, a_i, z_i)^T B(s'_j)``, ``M_target[i, j] = F̄(s'_i, π(s'_i, z_i), z_i)^T B̄(s'_j)``
    (already the minimum over the two target heads), ``discount[i]`` = γ times the
    dataset's discount of transition i. The next states ``s'_j`` of the other batch
    entries play ``s_+`` (sampled independently of transition i), so the squared term
    is averaged over the off-diagonal entries and the ``-2 F^T B(s_{t+1})`` term over the
    diagonal::

        1/2 mean_{i != j} (M_ij - γ_i M̄_ij)^2  -  mean_i M_ii

    (Eq. FB loss divided by 2, the scaling of the reference code).
    """
    target = discount.unsqueeze(-1) * M_target if discount.dim() == M.dim() - 1 else discount * M_target
    return 0.5 * _offdiag_mean((M - target.detach()) ** 2) - _diag_mean(M)


def orthonormality_loss(B: torch.Tensor) -> torch.Tensor:
    """Regulariser pushing ``E[B(s) B(s)^T]`` towards the identity (Appendix C)::

        -2 mean_i B_i^T B_i  +  mean_{i != j} (B_i^T B_j)^2

    the unbiased form of ``||E[B B^T] - I||^2`` up to a constant; ``B`` is ``n x d``.
    """
    cov = B @ B.transpose(-2, -1)
    return -2.0 * _diag_mean(cov) + _offdiag_mean(cov ** 2)


def actor_loss(Q1: torch.Tensor, Q2: torch.Tensor) -> torch.Tensor:
    """Deterministic actor-critic loss with clipped double-Q (Eq. policy from z):
    maximise ``min(F_1^T z, F_2^T z)`` at the policy's actions."""
    return -torch.minimum(Q1, Q2).mean(-1)


# --------------------------------------------------------------------------------------
# Conservatism (Chapter 3, Appendix C "Maximum value approximator", Appendix G)
# --------------------------------------------------------------------------------------
def conservative_penalty(q_samples: torch.Tensor, q_data: torch.Tensor) -> torch.Tensor:
    """CQL(H)'s penalty, Eq. (CQL logsumexp) -- also VC-FB's, MC-FB's, DVC-FB's and VC-SF's::

        mean_i logsumexp_k q_samples[k, i]  -  mean_i q_data[i]

    ``q_samples`` is ``... x K x n`` (K action samples of the maximum-value
    approximator μ for each of n items), ``q_data`` ``... x n`` (the dataset actions).
    For VC-FB the items are states and ``q = F(s, a, z)^T z``; for MC-FB they are the
    ``n x n`` (state, future state) pairs, flattened, with ``q = F(s, a, z)^T B(s_+)``.
    Without importance weights, as in the code that calibrated the budget τ (SPEC).
    """
    return torch.logsumexp(q_samples, dim=-2).mean(-1) - q_data.mean(-1)


ALPHA_MAX = 1e6


def alpha(log_alpha: torch.Tensor) -> torch.Tensor:
    """α = exp(log α) clamped to [0, 1e6] (Appendix G, α tuning)."""
    return torch.clamp(log_alpha.exp(), min=0.0, max=ALPHA_MAX)


def alpha_loss(log_alpha: torch.Tensor, penalty: torch.Tensor, budget: float) -> torch.Tensor:
    """Lagrangian dual descent on α, Eq. (α Lagrangian): ``-1/2 α (penalty - τ)``.

    Minimising it raises α while the penalty exceeds the budget τ and lowers it
    otherwise; the penalty is a constant here (only α learns from this loss).
    """
    return -0.5 * alpha(log_alpha) * (penalty.detach() - budget)


def alpha_loss_grad(log_alpha: torch.Tensor, penalty: torch.Tensor, budget: float) -> torch.Tensor:
    """``d alpha_loss / d log α`` in closed form, element-wise: ``-1/2 α (penalty - τ)``
    where ``exp(log α)`` lies inside the clamp of :func:`alpha` (autograd's convention for
    the clamp: the gradient passes on its closed interval), else 0. The compiled engine
    takes α's dual step with it instead of a nested autograd pass."""
    a = log_alpha.exp()
    inside = (a >= 0.0) & (a <= ALPHA_MAX)
    return torch.where(inside, -0.5 * a * (penalty.detach() - budget), torch.zeros_like(a))


# --------------------------------------------------------------------------------------
# Successor features and their features (Appendix C, USF)
# --------------------------------------------------------------------------------------
def laplacian_loss(phi: torch.Tensor, phi_next: torch.Tensor, reduction: str = "mean") -> torch.Tensor:
    """The smoothness term of the Laplacian-eigenfunction loss (Appendix C, Laplacian
    eigenfunctions), ``||φ(s_t) - φ(s_{t+1})||^2`` over the batch; the orthogonality term is
    :func:`orthonormality_loss`. ``reduction="mean"`` averages over the d features too, as
    the reference code (``agents/sf/models.py``: ``(z - next_z).pow(2).mean()``) whose
    numbers the thesis reports; ``"sum"`` sums them, the norm as written (d times stronger
    relative to the orthonormality term)."""
    sq = (phi - phi_next) ** 2
    if reduction == "mean":
        return sq.mean(-1).mean(-1)
    if reduction == "sum":
        return sq.sum(-1).mean(-1)
    raise ValueError(f"reduction must be 'mean' or 'sum', not {reduction!r}")


def td_loss(q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared TD error against a fixed target (Eq. USF loss with ``Q = ψ^T z``,
    and the critics of CQL and TD3)."""
    return ((q - target.detach()) ** 2).mean(-1)


def sf_vector_loss(P: torch.Tensor, next_P: torch.Tensor, z: torch.Tensor, phi_next: torch.Tensor,
                   gamma: torch.Tensor) -> torch.Tensor:
    """Successor features fitted as vectors, as the reference code's HILP on walker and
    cheetah: ``ψ_k(s, a, z) ≈ φ(s') + γ ψ'(s', a', z)`` with ψ' the target head whose
    ``ψ'^T z`` is smaller, the squared error averaged over the batch and the d features and
    summed over the heads k (where the thesis's Eq. (USF loss) fits the scalar ``ψ^T z``).

    ``P``: ``S x 2 x n x d``; ``next_P``: target heads at (s', a'), ``S x 2 x n x d``;
    ``z``: ``S x n x d``; ``phi_next``: ``S x n x d``; ``gamma``: ``S x n`` (γ times the
    data's discount). Returns ``S``."""
    with torch.no_grad():
        next_q = (next_P * z.unsqueeze(1)).sum(-1)  # S x 2 x n
        lower = (next_q[:, 0] < next_q[:, 1]).unsqueeze(-1)
        target = phi_next + gamma.unsqueeze(-1) * torch.where(lower, next_P[:, 0], next_P[:, 1])
    return ((P - target.unsqueeze(1)) ** 2).mean((-1, -2)).sum(1)


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """Asymmetric squared loss of IQL / HILP: ``mean |τ - 1(u < 0)| u^2`` with ``u = target - v``.

    ``expectile = 0.5`` is half the squared error; above 0.5 it fits an upper expectile.
    """
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return (weight * diff ** 2).mean(-1)


# --------------------------------------------------------------------------------------
# Zero-shot task inference
# --------------------------------------------------------------------------------------
def fb_task(B: torch.Tensor, reward: torch.Tensor, *, normalise: bool = True) -> torch.Tensor:
    """``z = E[r(s) B(s)]`` from reward-labelled states (Eq. Q from FB), scaled to norm
    sqrt(d) as in the reference code (the policies were trained on that sphere).
    ``B`` is ``... x n x d``, ``reward`` ``... x n``."""
    z = (reward.unsqueeze(-1) * B).mean(-2)
    return math.sqrt(B.shape[-1]) * nnf.normalize(z, dim=-1) if normalise else z


def sf_task(phi: torch.Tensor, reward: torch.Tensor, ridge: float = 1e-6) -> torch.Tensor:
    """``z = argmin_z E[(r(s) - φ(s)^T z)^2]`` (Eq. USF task inference) by least squares,
    with a tiny ridge so a rank-deficient φ still gives an answer."""
    d = phi.shape[-1]
    gram = phi.transpose(-2, -1) @ phi / phi.shape[-2]
    rhs = (phi.transpose(-2, -1) @ reward.unsqueeze(-1)).squeeze(-1) / phi.shape[-2]
    eye = torch.eye(d, dtype=phi.dtype, device=phi.device)
    return torch.linalg.solve(gram + ridge * eye, rhs.unsqueeze(-1)).squeeze(-1)


# --------------------------------------------------------------------------------------
# Baselines (Appendix C: USF with HILP features, GC-IQL, CQL, offline TD3)
# --------------------------------------------------------------------------------------
def clipped_double_q_target(reward: torch.Tensor, gamma: torch.Tensor, q1: torch.Tensor,
                            q2: torch.Tensor) -> torch.Tensor:
    """The TD3 / SAC / CQL critic target ``r + γ min(Q̄_1, Q̄_2)(s', a')`` (Fujimoto et al.
    2018; Appendix C "TD3" and "CQL": double Q networks, no entropy bonus in the backup as
    in the ExORL code the thesis adopts). ``gamma`` already holds γ times the dataset's
    discount; the result carries no gradient."""
    return (reward + gamma * torch.minimum(q1, q2)).detach()


def expectile_loss_by_advantage(adv: torch.Tensor, diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL's expectile regression as HIQL/HILP write it (the GC-IQL and HILP value losses,
    Appendix C): ``mean |τ - 1(adv < 0)| diff^2``, where the weight's sign comes from the
    advantage ``adv`` of the *target* networks (``r + γ min V̄(s', g) - mean V̄(s, g)``)
    and ``diff = r + γ V̄_k(s', g) - V_k(s, g)`` is head k's own residual. With
    ``adv = diff`` this is :func:`expectile_loss`."""
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)
    return (weight * diff ** 2).mean(-1)


def goal_reward(obs: torch.Tensor, goal: torch.Tensor, tol: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """The goal-reaching reward of GC-IQL and HILP (Park et al. 2023, 2024; SPEC
    "Baselines"): ``r = 0`` and the episode ends (mask 0) when ``s = g``, else ``r = -1``
    and mask 1. ``s = g`` means ``||s - g|| < tol``. Returns ``(reward, mask)``."""
    success = (torch.linalg.vector_norm(obs - goal, dim=-1) < tol).to(obs.dtype)
    return success - 1.0, 1.0 - success


def hilbert_value(phi_s: torch.Tensor, phi_g: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """HILP's goal-conditioned value ``V(s, g) = -||φ(s) - φ(g)||`` (Park et al. 2024,
    Hilbert representations; SPEC), with the squared distance clamped at ``eps`` so the
    square root's gradient stays finite at ``s = g``."""
    return -torch.sqrt(torch.clamp(((phi_s - phi_g) ** 2).sum(-1), min=eps))


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """``log N(x; mean, diag(exp(log_std))^2)`` summed over the last (action) dimension:
    the likelihood of GC-IQL's Gaussian actor (Appendix C, GC-IQL "Actor")."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def tanh_gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log-likelihood of ``a = tanh(u)``, ``u ~ N(mean, std^2)`` (SAC's squashed Gaussian,
    Haarnoja et al. 2018, Appendix C; CQL's actor): the Gaussian term minus
    ``sum log(1 - tanh(u)^2)``, written ``2 (log 2 - u - softplus(-2u))`` for stability."""
    correction = 2.0 * (math.log(2.0) - u - nnf.softplus(-2.0 * u))
    return gaussian_log_prob(u, mean, log_std) - correction.sum(-1)


def sac_actor_loss(q: torch.Tensor, log_pi: torch.Tensor, temperature: torch.Tensor) -> torch.Tensor:
    """SAC's policy loss ``mean(α log π(a|s) - Q(s, a))`` at reparameterised actions
    (Haarnoja et al. 2018; the thesis's CQL "inherits all functionality from a base soft
    actor-critic agent", Appendix C). ``temperature`` is α, one per seed (no gradient)."""
    return (temperature.detach().unsqueeze(-1) * log_pi - q).mean(-1)


def temperature_loss(log_temperature: torch.Tensor, log_pi: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """SAC's automatic entropy tuning: ``-mean(log α (log π + H_target))`` with the
    target entropy ``-|A|``; α rises while the policy's entropy is below the target."""
    return -(log_temperature.unsqueeze(-1) * (log_pi + target_entropy).detach()).mean(-1)


def awr_actor_loss(adv: torch.Tensor, log_prob: torch.Tensor, temperature: float,
                   clip: float = 100.0) -> torch.Tensor:
    """Advantage-weighted regression, GC-IQL's actor (Park et al. 2023, HIQL code;
    Appendix C table "IQL temperature" = 1): ``-mean(min(exp(β A), clip) log π(a|s, g))``
    with ``β`` the temperature multiplying the advantage as in HIQL and the weight
    clipped at 100 (SPEC). The advantage carries no gradient."""
    weight = torch.clamp(torch.exp(adv.detach() * temperature), max=clip)
    return -(weight * log_prob).mean(-1)
