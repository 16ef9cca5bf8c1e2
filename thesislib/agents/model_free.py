"""The model-free Chapter 5 baselines through stable-baselines3: SAC, PPO and the Oracle.

The zero-shot setting (Chapter 5, "Problem setting") lets an agent update its policy once
per simulated day from the transitions it has collected so far:

* **PPO** (Table "PPO hyperparameters"): one rollout of a day (144 ten-minute steps), then
  50 epochs of minibatch-32 updates, GAE(0.99, 0.95), clip 0.2, actor and critic of five
  200-wide tanh layers — stable-baselines3's PPO with ``n_steps`` = one day does exactly
  this.
* **SAC** (Table "SAC hyperparameters"): after each day, 20 epochs over the replay
  buffer in minibatches of 256 (the number of gradient steps grows with the buffer),
  two 256-wide ReLU layers, tau 0.005, reward scale 2.
* **Oracle** (Table "SAC Oracle hyperparameters"): SAC with the per-building tuned
  hyperparameters, pre-trained for ``periods`` passes over the same building and period
  (the thesis: 10 simulated years) with one gradient step per environment step, then
  deployed frozen.

All agents see the current and two previous observations (history 2, stacked by
:func:`thesislib.envs.buildings.interface.stack_history`, as PEARL's) and are scored with
the same reward as PEARL (phi = 0.001); the activations are the configs' ``activation``.
Their networks live on ``device`` ("cpu" or "cuda"; stable-baselines3's own "auto" is not
used, so a run names where it ran). The SAC table's "reward emissions parameter 1" is not
applied (and not a config field): in this package's units (kWh x gCO2/kWh) it would
weight emissions 1000 times more than the scored reward does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..envs.buildings.interface import stack_history
from ..nets import ACTIVATION_CLASSES, Activation
from ..utils import check_choice, check_positive, check_unit_interval


@dataclass(frozen=True)
class PPOConfig:
    """Table "PPO hyperparameters" (Appendix C), through stable-baselines3's PPO."""

    batch_size: int = 32
    """Minibatch size of the policy updates."""
    history: int = 2
    """Previous observations stacked beside the current one."""
    lr: float = 3e-4
    """Adam step size."""
    epochs: int = 50
    """Passes over each day's rollout per update."""
    discount: float = 0.99
    """gamma."""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation."""
    clip: float = 0.2
    """PPO's ratio clipping range."""
    layers: int = 5
    """Fully connected layers of the actor and the critic (hidden layers: one fewer)."""
    width: int = 200
    """Width of each hidden layer."""
    activation: Activation = "tanh"
    """Activation of the actor's and critic's hidden layers (Appendix C: Tanh)."""

    def __post_init__(self) -> None:
        owner = "PPOConfig"
        check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        check_positive(owner, batch_size=self.batch_size, lr=self.lr, epochs=self.epochs, clip=self.clip,
                        layers=self.layers, width=self.width)
        check_unit_interval(owner, discount=self.discount, gae_lambda=self.gae_lambda)
        if self.history < 0:
            raise ValueError(f"{owner}.history must be >= 0, not {self.history}")


@dataclass(frozen=True)
class SACConfig:
    """Table "SAC hyperparameters" (Appendix C), through stable-baselines3's SAC.

    The table's "reward emissions parameter 1" is not a field: SAC is scored and trained on
    the same reward as PEARL (phi = :data:`thesislib.envs.buildings.reward.PHI`); in this
    package's units (kWh x gCO2/kWh) phi = 1 would weight emissions 1000 times more than
    the scored reward does (:mod:`thesislib.agents.model_free`)."""

    batch_size: int = 256
    """Minibatch size of the gradient steps."""
    history: int = 2
    """Previous observations stacked beside the current one."""
    lr: float = 3e-4
    """Adam step size."""
    epochs: int = 20
    """Passes over the replay buffer after each simulated day."""
    discount: float = 0.99
    """gamma."""
    polyak: float = 0.005
    """tau of the target networks' Polyak averaging."""
    layers: int = 2
    """Hidden layers of the actor and the critics."""
    width: int = 256
    """Width of each hidden layer."""
    activation: Activation = "relu"
    """Activation of the hidden layers (Appendix C: ReLU)."""
    reward_scale: float = 2.0
    """Factor on the reward SAC learns from (the scored reward is unscaled)."""

    def __post_init__(self) -> None:
        owner = "SACConfig"
        check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        check_positive(owner, batch_size=self.batch_size, lr=self.lr, epochs=self.epochs, layers=self.layers,
                        width=self.width, reward_scale=self.reward_scale)
        check_unit_interval(owner, discount=self.discount, polyak=self.polyak)
        if self.history < 0:
            raise ValueError(f"{owner}.history must be >= 0, not {self.history}")


def gym_env(building, *, history: int, reward_scale: float = 1.0, log: list | None = None):
    """A Gymnasium env over a Chapter 5 building (each reset starts a fresh EnergyPlus run
    of its period), observing ``history + 1`` stacked observations; ``log`` (also the
    env's ``log`` attribute) collects each step's ``info`` with the unscaled reward as
    ``info["reward"]``."""
    import gymnasium as gym

    class BuildingEnv(gym.Env):
        def __init__(self):
            self.building, self.log = building, log
            n, a = self.building.obs_dim, self.building.action_dim
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, ((history + 1) * n,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (a,), np.float32)
            self.stack: list[np.ndarray] = []
            self.seen: list[np.ndarray] = []  # recent observations, to time the policy on

        def _obs(self, o):
            self.stack = (self.stack + [o])[-(history + 1):]
            out = stack_history(self.stack, history)
            self.seen = (self.seen + [out])[-64:]
            return out

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.stack = []
            o, info = self.building.reset()
            return self._obs(o), info

        def step(self, action):
            o, r, term, trunc, info = self.building.step(np.clip(action, -1, 1))
            if self.log is not None:
                self.log.append(info | {"reward": r})
            return self._obs(o), reward_scale * r, term, trunc, info

        def close(self):
            self.building.close()

    return BuildingEnv()


def _daily_sac_updates(epochs: int, batch_size: int):
    """A callback that sets SAC's gradient steps before each daily update to ``epochs``
    passes over the replay buffer."""
    from stable_baselines3.common.callbacks import BaseCallback

    class DailyEpochs(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self.model.gradient_steps = epochs * math.ceil(self.model.replay_buffer.size() / batch_size)

    return DailyEpochs()


def make_sac(env, cfg: SACConfig, *, seed: int, steps_per_day: int, buffer_size: int, daily: bool = True,
             device: str = "cpu"):
    import torch
    from stable_baselines3 import SAC

    from ..utils import run_device

    return SAC("MlpPolicy", env, learning_rate=cfg.lr, batch_size=cfg.batch_size, gamma=cfg.discount,
               buffer_size=max(buffer_size, cfg.batch_size),
               tau=cfg.polyak, learning_starts=0 if daily else cfg.batch_size,
               train_freq=(steps_per_day, "step") if daily else (1, "step"), gradient_steps=1,
               policy_kwargs={"net_arch": [cfg.width] * cfg.layers,
                              "activation_fn": getattr(torch.nn, ACTIVATION_CLASSES[cfg.activation])},
               seed=seed, device=run_device(device), verbose=0)


def make_ppo(env, cfg: PPOConfig, *, seed: int, steps_per_day: int, device: str = "cpu"):
    import torch
    from stable_baselines3 import PPO

    from ..utils import run_device

    hidden = [cfg.width] * (cfg.layers - 1)
    return PPO("MlpPolicy", env, learning_rate=cfg.lr, n_steps=steps_per_day, batch_size=cfg.batch_size,
               n_epochs=cfg.epochs, gamma=cfg.discount, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip,
               policy_kwargs={"net_arch": {"pi": hidden, "vf": hidden},
                              "activation_fn": getattr(torch.nn, ACTIVATION_CLASSES[cfg.activation])},
               seed=seed, device=run_device(device), verbose=0)


def policy_latency(model, obs: np.ndarray, repeats: int = 50) -> float:
    """Seconds per action of the trained policy (deterministic), on stored observations."""
    model.predict(obs[0], deterministic=True)
    start = time.perf_counter()
    for i in range(repeats):
        model.predict(obs[i % len(obs)], deterministic=True)
    return (time.perf_counter() - start) / repeats


def run_online(kind: str, building, *, steps: int, steps_per_day: int, seed: int, ppo: PPOConfig, sac: SACConfig,
               device: str = "cpu"):
    """SAC or PPO learning online for ``steps`` steps (one episode); returns the step
    infos and the policy's latency per action."""
    log: list[dict] = []
    if kind == "sac":
        env = gym_env(building, history=sac.history, reward_scale=sac.reward_scale, log=log)
        model = make_sac(env, sac, seed=seed, steps_per_day=steps_per_day, buffer_size=steps, device=device)
        model.learn(total_timesteps=steps, callback=_daily_sac_updates(sac.epochs, sac.batch_size))
    elif kind == "ppo":
        import warnings

        env = gym_env(building, history=ppo.history, log=log)
        with warnings.catch_warnings():  # batch 32 does not divide a day's 144 steps; sb3 warns
            warnings.filterwarnings("ignore", message="You have specified a mini-batch size")
            model = make_ppo(env, ppo, seed=seed, steps_per_day=steps_per_day, device=device)
        model.learn(total_timesteps=steps)
    else:
        raise ValueError(f"unknown model-free agent {kind!r}; choose 'sac' or 'ppo'")
    env.close()
    return log[:steps], policy_latency(model, np.array(env.seen))


def run_oracle(building, *, steps: int, periods: int, seed: int, sac: SACConfig, device: str = "cpu", ctx=None):
    """Pre-train SAC for ``periods`` passes over the building's period, then one frozen,
    deterministic pass that is scored; returns its step infos, its latency and the
    pre-training curve: each pass's unscaled reward, summed over the whole period (the
    exploring, learning policy's; the scored pass's own sum is comparable).

    With a :class:`thesislib.results.RunContext` the pre-training checkpoints after every
    pass (:func:`sac_state`) and a killed run resumes from its last one to the same
    numbers: each pass is one ``learn`` call in either case."""
    env = gym_env(building, history=sac.history, reward_scale=sac.reward_scale)
    model = make_sac(env, sac, seed=seed, steps_per_day=steps, buffer_size=periods * steps, daily=False,
                     device=device)
    done, curve = 0, []
    resumed = ctx.resume() if ctx is not None else None
    if resumed is not None:
        done = load_sac_state(model, resumed[0])
        curve = [float(r) for r in resumed[0]["pretrain_rewards"]]
    for period in range(done, periods):
        env.log = []
        model.learn(total_timesteps=steps, reset_num_timesteps=period == 0)
        curve.append(float(sum(i["reward"] for i in env.log[:steps])))
        if ctx is not None and period + 1 < periods:
            ctx.checkpoint(sac_state(model) | {"periods": period + 1, "pretrain_rewards": np.array(curve)},
                           (period + 1) * steps)
    log: list[dict] = []
    env.log = log  # only the deployment pass is scored
    obs, _ = env.reset(seed=seed)
    finished, latency = False, []
    while not finished:
        start = time.perf_counter()
        action, _ = model.predict(obs, deterministic=True)
        latency.append(time.perf_counter() - start)
        obs, _, term, trunc, _ = env.step(action)
        finished = term or trunc
    env.close()
    return log, float(np.mean(latency)), curve


#: the replay buffer's arrays (stable-baselines3's ReplayBuffer)
_BUFFER = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def sac_state(model) -> dict:
    """What an sb3 SAC needs to continue to the same numbers, as plain arrays and tensors
    (no pickles): the networks' and optimisers' state dicts, the entropy coefficient, the
    replay buffer, the step counters, the last observation and every generator SAC draws
    from (torch's, numpy's and Python's global ones, the action space's and, on a GPU,
    CUDA's). Tested on CPU."""
    import random

    import torch

    b = model.replay_buffer
    return {"params": model.get_parameters(), "log_ent_coef": model.log_ent_coef.detach().cpu().clone(),
            "buffer": {k: getattr(b, k) for k in _BUFFER}, "pos": int(b.pos), "full": bool(b.full),
            "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
            "episode_num": int(model._episode_num), "last_obs": np.asarray(model._last_obs),
            "last_episode_starts": np.asarray(model._last_episode_starts),
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
                    "action_space": model.action_space.np_random,
                    # SAC samples its actions on the model's device
                    "cuda": torch.cuda.get_rng_state_all() if model.device.type == "cuda" else []}}


def load_sac_state(model, state: dict) -> int:
    """Load :func:`sac_state` into a SAC made as the checkpointed one was, start its
    environment's next EnergyPlus run (the one the killed process had begun; EnergyPlus is
    deterministic, so its first observation must equal the stored one) and restore the
    generators last; returns the passes done."""
    import random

    import torch

    model.set_parameters(state["params"], exact_match=True, device=model.device)
    model.log_ent_coef.data.copy_(state["log_ent_coef"].to(model.device))
    b = model.replay_buffer
    for k in _BUFFER:
        getattr(b, k)[...] = state["buffer"][k]
    b.pos, b.full = state["pos"], state["full"]
    model.num_timesteps, model._n_updates = state["num_timesteps"], state["n_updates"]
    model._episode_num = state["episode_num"]
    first = model.env.reset()
    if not np.allclose(first, state["last_obs"], rtol=1e-6, atol=1e-6):
        raise RuntimeError("the Oracle's resumed building does not start where the checkpoint says (EnergyPlus "
                           "should be deterministic); delete the run's checkpoint to start afresh")
    model._last_obs, model._last_episode_starts = state["last_obs"], state["last_episode_starts"]
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    model.action_space._np_random = rng["action_space"]
    if rng["cuda"]:
        torch.cuda.set_rng_state_all(rng["cuda"])
    return int(state["periods"])
