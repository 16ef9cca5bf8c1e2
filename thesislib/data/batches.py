"""Training batches drawn on tensors: the dataset held as torch tensors on the run's
device, the rows drawn with one ``torch.Generator`` per seed.

:class:`TensorBatches` is what :func:`thesislib.training.train` samples from. It draws
what the numpy samplers draw (:meth:`.dataset.OfflineDataset.sample` and
:func:`.sequences.sample_sequences`): uniform transitions, FB's future observation
``observation[r + k - 1]`` with ``k ~ Geometric(1 - gamma)`` truncated at the episode's
end, and the zero-padded trajectory windows of :mod:`.sequences`. Nothing leaves the
device, and the S seeds' rows are gathered in one indexing call per field.

Seed ``s`` draws from its own generator, seeded from ``numpy.random.SeedSequence([s,
0])``, and its draws do not depend on which other seeds share the run: seed ``k`` of a
stacked run sees exactly the batches a separate run of seed ``k`` would. The stream is
not numpy's: a run sampled with :class:`TensorBatches` sees other batches than one
sampled with the numpy samplers (:class:`NumpyBatches`, ``train(..., sampler="numpy")``),
so its numbers differ from the numpy stream's as another seed's would.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .dataset import OfflineDataset
from .sequences import sample_stacked_sequences


def seed_generator(seed: int, device: torch.device | str = "cpu", stream: int = 0) -> torch.Generator:
    """A generator on ``device`` seeded from ``SeedSequence([seed, stream])`` (the pair that
    seeds the numpy batch generators, ``default_rng([seed, 0])``)."""
    state = int(np.random.SeedSequence([int(seed), int(stream)]).generate_state(1, np.uint64)[0])
    return torch.Generator(device=device).manual_seed(state)


class TensorBatches:
    """Batches of ``dataset`` for the stacked ``seeds``, on ``device``.

    ``future_gamma``: also draw FB's future observation (as ``OfflineDataset.sample``).
    ``window``: draw trajectory windows of that many steps instead (>= 2; as
    ``sequences.sample_sequences``), ``observation`` / ``backward_observation`` being the
    views the windows read (Chapter 4's partially observed views)."""

    def __init__(self, dataset: OfflineDataset, seeds: Sequence[int], *, device: torch.device | str = "cpu",
                 future_gamma: float | None = None, window: int = 0, observation: np.ndarray | None = None,
                 backward_observation: np.ndarray | None = None):
        if window and window < 2:
            raise ValueError(f"a window needs at least 2 steps (t and t+1), got {window}")
        if future_gamma is not None and not 0.0 < future_gamma < 1.0:
            raise ValueError(f"future_gamma must lie in (0, 1), not {future_gamma}")
        self.device = torch.device(device)
        self.seeds = tuple(int(s) for s in seeds)
        self.future_gamma, self.window = future_gamma, int(window)
        dev = self.device

        def t(x, dtype=torch.float32):
            return None if x is None else torch.as_tensor(np.asarray(x), dtype=dtype, device=dev)

        view = dataset.observation if observation is None else observation
        for name, arr in (("observation", observation), ("backward_observation", backward_observation)):
            if arr is not None and np.shape(arr)[0] != len(dataset.observation):
                raise ValueError(f"the {name} view has {np.shape(arr)[0]} rows, the dataset {len(dataset.observation)}")
        self.obs, self.obs_backward = t(view), t(backward_observation)
        self.action, self.discount, self.reward = t(dataset.action), t(dataset.discount), t(dataset.reward)
        self.rows = t(dataset.transitions, torch.long)
        episode = dataset._row_episode
        self.first = t(dataset.episode_start[episode], torch.long)  # each row's episode reset row
        self.last = t(dataset._episode_end[episode] - 1, torch.long)  # and its last row
        self.generators = [seed_generator(s, dev) for s in self.seeds]

    # ------------------------------------------------------------------ drawing
    def _draw(self, n: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Each seed's rows (``S x n``) and, with ``future_gamma``, its geometric offsets,
        drawn from that seed's generator in that order."""
        rows, ks = [], []
        for g in self.generators:
            rows.append(self.rows[torch.randint(len(self.rows), (n,), generator=g, device=self.device)])
            if self.future_gamma is not None and not self.window:
                ks.append(torch.empty(n, device=self.device).geometric_(1 - self.future_gamma, generator=g).long())
        return torch.stack(rows), torch.stack(ks) if ks else None

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        """One batch per seed, stacked along a leading seed dimension (``S x n x ...``)."""
        if batch_size <= 0:
            raise ValueError(f"batch_size must be positive, got {batch_size}")
        r, k = self._draw(batch_size)
        if self.window:
            return self._windows(r)
        out = {"obs": self.obs[r - 1], "action": self.action[r], "next_obs": self.obs[r],
               "discount": self.discount[r]}
        if self.reward is not None:
            out["reward"] = self.reward[r]
        if k is not None:
            out["future_obs"] = self.obs[torch.minimum(r + k - 1, self.last[r])]
        return out

    def _windows(self, r: torch.Tensor) -> dict[str, torch.Tensor]:
        """:func:`.sequences.windows` on tensors, for ``S x n`` rows."""
        L = self.window
        offsets = torch.arange(-(L - 2), 2, device=self.device)  # tau - t
        start = self.first[r].unsqueeze(-1)
        obs_rows = r.unsqueeze(-1) - 1 + offsets  # S x n x L: the observation row of o_tau
        valid = obs_rows >= start
        here = r.unsqueeze(-1).expand_as(obs_rows)
        safe = torch.where(valid, obs_rows, here)
        act_valid = valid & (offsets <= 0)  # a_tau is in the data for tau <= t
        prev_valid = obs_rows - 1 >= start  # a_{tau-1} exists once tau >= 1
        act_rows = torch.where(act_valid, obs_rows + 1, here)
        prev_rows = torch.where(prev_valid, obs_rows, here)

        def masked(x: torch.Tensor, idx: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
            return torch.where(keep.unsqueeze(-1), x[idx], 0.0)

        out = {"seq_obs": masked(self.obs, safe, valid), "seq_action": masked(self.action, act_rows, act_valid),
               "seq_prev_action": masked(self.action, prev_rows, prev_valid), "seq_mask": valid}
        if self.obs_backward is not None:
            out["seq_obs_backward"] = masked(self.obs_backward, safe, valid)
        out["obs"], out["next_obs"] = out["seq_obs"][:, :, -2], out["seq_obs"][:, :, -1]
        out["action"], out["discount"] = self.action[r], self.discount[r]
        if self.reward is not None:
            out["reward"] = self.reward[r]
        return out

    # ------------------------------------------------------------- checkpoints
    def state(self) -> list[torch.Tensor]:
        """The generators' states (CPU byte tensors: they load with ``weights_only=True``)."""
        return [g.get_state() for g in self.generators]

    def load_state(self, states: Sequence[torch.Tensor]) -> None:
        if len(states) != len(self.generators) or not all(isinstance(s, torch.Tensor) for s in states):
            raise ValueError(f"expected {len(self.generators)} torch generator states (one per seed); a "
                             "checkpoint of the numpy sampler resumes with train(..., sampler='numpy')")
        for g, s in zip(self.generators, states):
            g.set_state(s.cpu())


class NumpyBatches:
    """The numpy batch stream, with :class:`TensorBatches`'s interface: seed ``s`` draws
    from ``numpy.random.default_rng([s, 0])`` through
    :func:`thesislib.training.sample_stacked` (``window``:
    :func:`.sequences.sample_stacked_sequences` with the views), as every run did before
    the tensor sampler. ``device`` is accepted and unused: the arrays stay in numpy."""

    def __init__(self, dataset: OfflineDataset, seeds: Sequence[int], *, device=None,
                 future_gamma: float | None = None, window: int = 0, **views):
        from ..training import _batch_rngs

        self.dataset, self.future_gamma, self.window, self.views = dataset, future_gamma, int(window), views
        self.rngs = _batch_rngs(seeds)

    def sample(self, batch_size: int) -> dict[str, np.ndarray]:
        from ..training import sample_stacked

        if self.window:
            return sample_stacked_sequences(self.dataset, self.rngs, batch_size, self.window, **self.views)
        return sample_stacked(self.dataset, self.rngs, batch_size, self.future_gamma)

    def state(self) -> list[dict]:
        return [r.bit_generator.state for r in self.rngs]

    def load_state(self, states: Sequence[dict]) -> None:
        if len(states) != len(self.rngs) or not all(isinstance(s, dict) for s in states):
            raise ValueError("this checkpoint was written by the torch sampler: resume it with "
                             "train(..., sampler='torch')")
        for rng, s in zip(self.rngs, states):
            rng.bit_generator.state = s
