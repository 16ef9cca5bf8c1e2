"""Agents.

Chapters 3-4 (zero-shot RL from offline data) build every agent through :func:`make`::

    agent = make("vcfb", obs_dim, action_dim, for_domain(preset.fb, "walker"), seeds=(0, 1, 2))
    metrics = agent.update(batch, step)          # batch fields are seeds x batch x ...
    z = agent.infer_task(obs, rewards)           # seeds x d
    actions = agent.act(obs, z)                  # seeds x n x action_dim

========  ===========================================  ===============================
name      method                                       module
========  ===========================================  ===============================
fb        forward-backward representations             :mod:`.fb`
vcfb      value-conservative FB                        :mod:`.fb` (``conservative="value"``)
mcfb      measure-conservative FB                      :mod:`.fb` (``conservative="measure"``)
dvcfb     directed value-conservative FB               :mod:`.fb` (``conservative="directed"``)
fbm       FB with memory (FB-M, Chapter 4)             :mod:`.fb` (``memory=config.memory``, GRU by default)
fb_stack  FB on the 4 most recent (obs, action) pairs  :mod:`.fb` (``memory="stack"``)
oracle    FB on the fully observed MDP (Chapter 4)     :mod:`.fb` (FB; the name marks the runs)
vcsf      value-conservative USF (Laplacian features)  :mod:`.sf`
sf_lap    USF with Laplacian-eigenfunction features    :mod:`.sf`
hilp      USF with HILP features                       :mod:`.sf`
gciql     goal-conditioned IQL                         :mod:`.offline`
cql       CQL (single task, relabelled data)           :mod:`.offline`
td3       offline TD3 (single task, relabelled data)   :mod:`.offline`
========  ===========================================  ===============================

Chapter 5's building controllers live in :mod:`.pearl`, :mod:`.baselines` and
:mod:`.model_free`.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
from collections.abc import Sequence
from dataclasses import dataclass

from .base import AgentConfigError
from .fb import FBConservatismConfig, FBModelConfig, FBTrainConfig
from .memory import MemoryModelConfig
from .offline import OfflineBaselineConfig
from .sf import HILPConfig, USFConfig
from ..training import EvalProtocolConfig


@dataclass(frozen=True)
class FBConfig(FBModelConfig, FBTrainConfig, FBConservatismConfig, MemoryModelConfig, USFConfig, HILPConfig,
               EvalProtocolConfig):
    """Everything one run of an FB-family or USF agent reads (Table "Hyperparameters for
    FB and USF", Appendix C): the union of the parts, each declared beside the code that
    reads it -- the networks (:class:`~.fb.FBModelConfig`), training
    (:class:`~.fb.FBTrainConfig`), the conservative penalty
    (:class:`~.fb.FBConservatismConfig`), memory (:class:`~.memory.MemoryModelConfig`),
    the USF and HILP baselines (:class:`~.sf.USFConfig`, :class:`~.sf.HILPConfig`) and the
    evaluation protocol (:class:`~thesislib.training.EvalProtocolConfig`). It is one flat
    value, so a run's cache key hashes all of it and :func:`dataclasses.replace` changes
    any field; each agent reads the parts it needs."""


#: name -> (module, class, keyword arguments, config family)
AGENTS: dict[str, tuple[str, str, dict, str]] = {
    "fb": (".fb", "FB", {"conservative": "none"}, "fb"),
    "vcfb": (".fb", "FB", {"conservative": "value"}, "fb"),
    "mcfb": (".fb", "FB", {"conservative": "measure"}, "fb"),
    "dvcfb": (".fb", "FB", {"conservative": "directed"}, "fb"),
    "fbm": (".fb", "FB", {"memory": "auto"}, "fb"),
    "fb_stack": (".fb", "FB", {"memory": "stack"}, "fb"),
    "oracle": (".fb", "FB", {"conservative": "none"}, "fb"),
    "vcsf": (".sf", "SF", {"features": "laplacian", "conservative": "value"}, "fb"),
    "sf_lap": (".sf", "SF", {"features": "laplacian", "conservative": "none"}, "fb"),
    "hilp": (".sf", "SF", {"features": "hilp", "conservative": "none"}, "fb"),
    "gciql": (".offline", "GCIQL", {}, "offline"),
    "cql": (".offline", "CQL", {}, "offline"),
    "td3": (".offline", "TD3", {}, "offline"),
}
AGENT_NAMES: tuple[str, ...] = tuple(AGENTS)
#: agents trained on reward-relabelled data, one agent per task (the thesis's single-task baselines)
SINGLE_TASK: frozenset[str] = frozenset({"cql", "td3"})


class UnknownAgentError(ValueError):
    """An agent name that :func:`make` does not know."""


def config_family(name: str) -> str:
    """``"fb"`` (the preset's :class:`FBConfig`) or ``"offline"``
    (:class:`~.offline.OfflineBaselineConfig`)."""
    return _entry(name)[3]


def _entry(name: str):
    try:
        return AGENTS[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), AGENT_NAMES, n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        raise UnknownAgentError(f"unknown agent {name!r}.{hint} Known agents: {', '.join(AGENT_NAMES)}.") from None


def for_domain(config, domain: str):
    """The config with the domain's latent dimension and discount (the maze uses
    d = 100 and γ = 0.99, Appendix C), as the agents read ``config.d`` / ``config.discount``;
    on ``hilp_reference_domains`` (walker, cheetah) HILP's value discount and SF loss are
    the reference code's (γ = 0.96, the vector loss)."""
    if domain in getattr(config, "hilp_reference_domains", ()):
        return dataclasses.replace(config, hilp_discount=config.hilp_discount_reference, hilp_sf_loss="vector")
    if domain != "point_mass_maze":
        return config
    changes = {}
    if hasattr(config, "d_maze"):
        changes["d"] = config.d_maze
    if hasattr(config, "discount_maze"):
        changes["discount"] = config.discount_maze
    return dataclasses.replace(config, **changes)


def make(name: str, obs_dim: int, action_dim: int, config, *, seeds: Sequence[int] = (0,),
         device="cpu"):
    """Build agent ``name`` (one of :data:`AGENT_NAMES`) for ``len(seeds)`` stacked seeds.

    ``config`` is the preset's config of the agent's family (:func:`config_family`) or a
    whole :class:`~thesislib.presets.Preset` (its ``fb`` or ``offline`` field is used);
    ``device`` is ``"cpu"``, ``"cuda"``, ``"auto"`` or a ``torch.device``.
    """
    module, cls, kwargs, family = _entry(name)
    if hasattr(config, "fb") and hasattr(config, "offline"):  # a Preset
        config = getattr(config, family)
    expected = FBConfig if family == "fb" else OfflineBaselineConfig
    if not isinstance(config, expected):
        raise AgentConfigError(f"agent {name!r} takes a {expected.__name__} (or a Preset), "
                               f"got {type(config).__name__}")
    agent_cls = getattr(importlib.import_module(module, __name__), cls)
    return agent_cls(int(obs_dim), int(action_dim), config, seeds=tuple(seeds), device=device, **kwargs)


__all__ = ["make", "for_domain", "FBConfig", "OfflineBaselineConfig", "config_family", "AGENTS", "AGENT_NAMES", "SINGLE_TASK",
           "UnknownAgentError", "AgentConfigError"]
