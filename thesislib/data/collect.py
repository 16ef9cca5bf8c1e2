"""Collecting datasets from scratch in the ExORL format.

``random`` takes uniform actions; ``rnd`` and ``diayn`` are the URLB exploration agents
of :mod:`.explore`, trained online on their intrinsic reward while everything they
experience is written out. The learning agents run ``ExploreConfig.envs`` environments
in lock-step (one batched actor call per step for all of them, one update every
``ExploreConfig.update_every`` environment steps), each environment its own episode.
Collection is resumable: for ``random`` each episode's seed depends only on the
collection seed and its index, so episodes already in the buffer folder are skipped; the
learning agents checkpoint themselves (networks, optimisers, replay buffer, random
generators) atomically after a batch of episodes and continue from there.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..results import atomic_write_json
from .exorl import _NAME, buffer_dir, existing_indices, write_episode

AGENTS = ("random", "rnd", "diayn")


def rollout_episode(env, policy, rng: np.random.Generator, on_step=None) -> dict:
    """One episode in ExORL layout: T+1 rows, row 0 the reset observation (dummy action).

    ``policy(obs, rng) -> action``; ``on_step(obs, action, discount, next_obs)`` is called
    after every step (online learners update there)."""
    from ..envs.wrappers import flatten

    spec = env.action_spec()
    ts = env.reset()
    obs, act, rew, disc, phys = [flatten(ts.observation)], [np.zeros(spec.shape, np.float32)], [0.0], [1.0], \
        [env.physics.get_state().copy()]
    while not ts.last():
        a = np.asarray(policy(obs[-1], rng), dtype=np.float32)
        ts = env.step(a)
        nxt = flatten(ts.observation)
        if on_step is not None:
            on_step(obs[-1], a, ts.discount, nxt)
        obs.append(nxt)
        act.append(a)
        rew.append(ts.reward)
        disc.append(ts.discount)
        phys.append(env.physics.get_state().copy())
    return {"observation": np.array(obs, np.float32), "action": np.array(act, np.float32),
            "reward": np.array(rew, np.float32), "discount": np.array(disc, np.float32),
            "physics": np.array(phys, np.float64)}


def collect(task: str, episodes: int, root, *, agent: str = "random", seed: int = 0,
            dynamics_scale: float | None = None, progress: bool = True, explore=None,
            checkpoint_every: int = 5) -> dict:
    """Collect ``episodes`` episodes of ``task``'s domain into
    ``<root>/<domain>/<agent>[_scale<scale>]/buffer``; returns throughput numbers."""
    from .. import envs

    if agent not in AGENTS:
        raise ValueError(f"unknown collection agent {agent!r}; implemented: {AGENTS}")
    domain, _ = envs.split_name(task)
    algo = agent if dynamics_scale is None else f"{agent}_scale{dynamics_scale:g}"
    folder = buffer_dir(root, domain, algo)
    folder.mkdir(parents=True, exist_ok=True)
    if agent != "random":
        return _collect_learning(task, episodes, folder, agent=agent, seed=seed, dynamics_scale=dynamics_scale,
                                 progress=progress, cfg=explore, checkpoint_every=checkpoint_every)
    done = existing_indices(folder)
    todo = [i for i in range(episodes) if i not in done]
    steps, start = 0, time.perf_counter()
    for idx in tqdm(todo, desc=f"collect {domain}/{algo}", disable=not progress):
        env = envs.make(task, seed=seed * 1_000_003 + idx, dynamics_scale=dynamics_scale)
        spec = env.action_spec()

        def policy(obs, rng, lo=spec.minimum, hi=spec.maximum):
            return rng.uniform(lo, hi)

        ep = rollout_episode(env, policy, np.random.default_rng([seed, idx]))
        write_episode(folder, idx, ep)
        steps += len(ep["observation"]) - 1
    return _record(folder, task=task, agent=agent, episodes=episodes, new_episodes=len(todo), steps=steps,
                   seconds=time.perf_counter() - start, dynamics_scale=dynamics_scale)


def _record(folder: Path, *, steps: int, seconds: float, **info) -> dict:
    """Write ``collection.json`` beside the buffer folder (throughput included) and return it."""
    info |= {"steps": steps, "seconds": seconds, "steps_per_second": steps / seconds if seconds else None}
    atomic_write_json(Path(folder).parent / "collection.json", info)
    return info


def _collect_learning(task, episodes, folder: Path, *, agent, seed, dynamics_scale, progress, cfg,
                      checkpoint_every) -> dict:
    """Lock-step collection: ``cfg.envs`` environments run episodes ``idx .. idx+E-1``
    together, one batched actor call per step; one update every ``cfg.update_every``
    environment steps (all environments counted). The agent checkpoints after a batch of
    episodes whenever it crosses a multiple of ``checkpoint_every`` episodes (and at the
    end); a resumed collection equals an uninterrupted one when the earlier call asked for
    a multiple of ``cfg.envs`` episodes (the batches then line up)."""
    import torch

    from .. import envs
    from ..envs.wrappers import flatten, obs_dim
    from ..results import atomic_torch_save, from_plain_state, to_plain_state
    from .explore import ExploreConfig, Explorer, ReplayBuffer

    cfg = cfg or ExploreConfig(agent=agent)
    if cfg.agent != agent:
        raise ValueError(f"explore config is for {cfg.agent!r}, collection asked for {agent!r}")
    if cfg.envs < 1 or cfg.update_every < 1:
        raise ValueError(f"explore config needs envs >= 1 and update_every >= 1, got {cfg.envs}, {cfg.update_every}")
    probe = envs.make(task, seed=seed, dynamics_scale=dynamics_scale)
    d_obs, act_spec = obs_dim(probe), probe.action_spec()
    torch.manual_seed(seed)
    explorer = Explorer(d_obs, act_spec.shape[0], cfg)
    buffer = ReplayBuffer(d_obs, act_spec.shape[0], explorer.skill_dim)
    rng, gen = np.random.default_rng(seed), torch.Generator().manual_seed(seed)
    ckpt_path = folder.parent / "agent_checkpoint.pt"
    first, state = 0, {"skill": None, "steps": 0}
    done = existing_indices(folder)
    if ckpt_path.exists():
        # plain tensors, arrays and numbers only: loading runs no code from the file
        ckpt = from_plain_state(torch.load(ckpt_path, weights_only=True, map_location="cpu"))
        explorer.load_state_dict(ckpt["model"])
        explorer.opt_actor.load_state_dict(ckpt["opt_actor"])
        explorer.opt_critic.load_state_dict(ckpt["opt_critic"])
        explorer.opt_intr.load_state_dict(ckpt["opt_intr"])
        for k in ("obs_rms", "intr_rms"):
            if k in ckpt:
                getattr(explorer, k).load_state(ckpt[k])
        buffer.load({k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in ckpt["buffer"].items()})
        rng.bit_generator.state = ckpt["rng"]
        gen.set_state(ckpt["gen"])
        first, state["steps"] = ckpt["episode"], ckpt["steps"]
    elif done:
        # episodes without an agent checkpoint (e.g. a download): kept and counted, never
        # continued (the agent that produced them is gone)
        if len(done) >= episodes:
            return _record(folder, task=task, agent=agent, episodes=episodes, new_episodes=0, steps=0,
                           seconds=0.0, dynamics_scale=dynamics_scale, config=cfg)
        raise ValueError(f"{folder} holds {len(done)} episodes but no agent checkpoint to continue from; "
                         f"ask for at most {len(done)} episodes or use an empty root")
    # files past the checkpoint come from an interrupted batch: they are collected again
    for p in folder.glob("*.npz"):
        m = _NAME.match(p.name)
        if m and int(m["idx"]) >= first:
            p.unlink()
    start, new_steps = time.perf_counter(), 0
    eye = np.eye(explorer.skill_dim, dtype=np.float32)
    bar = tqdm(total=max(episodes - first, 0), desc=f"collect {folder.parent.name}", disable=not progress)
    idx = first
    while idx < episodes:
        stop = min(idx + cfg.envs, episodes)
        batch = [envs.make(task, seed=seed * 1_000_003 + i, dynamics_scale=dynamics_scale) for i in range(idx, stop)]
        n = len(batch)
        steps = [env.reset() for env in batch]
        obs = np.stack([flatten(ts.observation) for ts in steps])
        rows = {"observation": [obs], "action": [np.zeros((n, *act_spec.shape), np.float32)],
                "reward": [np.zeros(n, np.float32)], "discount": [np.ones(n, np.float32)],
                "physics": [np.stack([env.physics.get_state().copy() for env in batch])]}
        t, skill = 0, None
        while not steps[0].last():
            if explorer.skill_dim and t % cfg.skill_every == 0:
                skill = eye[rng.integers(explorer.skill_dim, size=n)]
            if state["steps"] < cfg.seed_steps:
                action = rng.uniform(act_spec.minimum, act_spec.maximum, size=(n, *act_spec.shape))
            else:
                action = explorer.act(obs, skill, rng)
            action = np.asarray(action, np.float32)
            steps = [env.step(a) for env, a in zip(batch, action)]
            if len({ts.last() for ts in steps}) != 1:
                raise RuntimeError(f"{task}: lock-step environments ended their episodes at different steps")
            nxt = np.stack([flatten(ts.observation) for ts in steps])
            disc = np.array([ts.discount for ts in steps], np.float32)
            for e in range(n):
                buffer.add(obs[e], action[e], disc[e], nxt[e], None if skill is None else skill[e])
            before, state["steps"] = state["steps"], state["steps"] + n
            if state["steps"] >= cfg.seed_steps:
                for _ in range(state["steps"] // cfg.update_every - max(before, cfg.seed_steps - 1) // cfg.update_every):
                    explorer.update(buffer.sample(cfg.batch_size, rng, explorer.skill_dim > 0), gen)
            rows["observation"].append(nxt)
            rows["action"].append(action)
            rows["reward"].append(np.array([ts.reward for ts in steps], np.float32))
            rows["discount"].append(disc)
            rows["physics"].append(np.stack([env.physics.get_state().copy() for env in batch]))
            obs, t = nxt, t + 1
        arrays = {k: np.stack(v, 1) for k, v in rows.items()}  # (n, T+1, ...)
        for e in range(n):
            write_episode(folder, idx + e, {k: v[e].astype(np.float64 if k == "physics" else np.float32)
                                            for k, v in arrays.items()})
        new_steps += n * t
        bar.update(n)
        if stop // checkpoint_every > idx // checkpoint_every or stop == episodes:
            atomic_torch_save(ckpt_path, to_plain_state({
                "model": explorer.state_dict(), "opt_actor": explorer.opt_actor.state_dict(),
                "opt_critic": explorer.opt_critic.state_dict(), "opt_intr": explorer.opt_intr.state_dict(),
                **({k: getattr(explorer, k).state() for k in ("obs_rms", "intr_rms")} if agent == "rnd" else {}),
                # the buffer as tensors: a field can be empty (no skills), and the bytes of an
                # empty array pickle as a call that weights_only refuses
                "buffer": {k: torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v
                           for k, v in buffer.state().items()},
                "rng": rng.bit_generator.state, "gen": gen.get_state(),
                "episode": stop, "steps": state["steps"]}))
        idx = stop
    bar.close()
    return _record(folder, task=task, agent=agent, episodes=episodes, new_episodes=max(episodes - first, 0),
                   steps=new_steps, seconds=time.perf_counter() - start, dynamics_scale=dynamics_scale, config=cfg)


#: the task whose reward is recorded at collection time (any task of the domain would do:
#: datasets are relabelled for every task later)
COLLECTION_TASK = {"walker": "walker_stand", "quadruped": "quadruped_stand",
                   "point_mass_maze": "point_mass_maze_reach_top_left", "jaco": "jaco_reach_top_left",
                   "cheetah": "cheetah_run"}


def collect_preset(preset, root, *, domains=None, agents=None, progress: bool = True) -> list[dict]:
    """Collect every (domain, agent) dataset of a preset's :class:`DatasetsConfig`."""
    from ..presets import get_preset
    from .explore import explore_config

    cfg = get_preset(preset).datasets
    out = []
    for domain in domains or cfg.domains:
        for agent in agents or cfg.agents:
            explore = explore_config(agent, cfg)
            info = collect(COLLECTION_TASK[domain], cfg.episodes, root, agent=agent, explore=explore,
                           progress=progress)
            print(f"{domain}/{agent}: {info['new_episodes']} new episodes, "
                  f"{info['steps_per_second'] or 0:.0f} steps/s", flush=True)
            out.append(info)
    return out
