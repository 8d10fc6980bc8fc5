"""The authors' TD3 hyperparameters per environment family (SPEC section 3; rl-baselines3-zoo style).

Named sets of TD3Config values; which env takes which set is the experiment config's business
(`salas_ray.envs.registration.preset_family`, `td3.preset: auto`).

`apply_preset(config, name)` sets every knob the table names and leaves the rest alone:

| | ReacherTracker20 | Swimmer20 | Ant |
|---|---|---|---|
| gamma | 0.98 | 0.98 | 0.99 |
| buffer | 1e6 | 1e5 | 1e6 |
| learning_starts | 1e4 | 1e4 | 1e4 |
| batch | 128 | 64 | 100 |
| lr (actor, critic) | 1e-3 | 1e-3 | 1e-3 |
| train freq / gradient steps | 1 / 1 | 16 / 16 | per episode / per episode |
| exploration noise | Normal 0.1 | OU 0.2 | Normal 0.1 |
| net | [256, 256] | [256, 256] | [400, 300] |
"""

from __future__ import annotations

from typing import Any, Dict

from salas_ray.td3.td3 import TD3Config

PRESETS: Dict[str, Dict[str, Any]] = {
    "reacher_tracker": {
        "training": dict(gamma=0.98, replay_buffer_config={"capacity": 1_000_000},
                         num_steps_sampled_before_learning_starts=10_000, train_batch_size_per_learner=128,
                         actor_lr=1e-3, critic_lr=1e-3, exploration_noise="gaussian",
                         exploration_noise_sigma=0.1),
        "env_runners": dict(rollout_fragment_length=1, batch_mode="truncate_episodes"),
        "hiddens": [256, 256],
    },
    "swimmer": {
        "training": dict(gamma=0.98, replay_buffer_config={"capacity": 100_000},
                         num_steps_sampled_before_learning_starts=10_000, train_batch_size_per_learner=64,
                         actor_lr=1e-3, critic_lr=1e-3, exploration_noise="ou",
                         exploration_noise_sigma=0.2),
        "env_runners": dict(rollout_fragment_length=16, batch_mode="truncate_episodes"),
        "hiddens": [256, 256],
    },
    "ant": {
        "training": dict(gamma=0.99, replay_buffer_config={"capacity": 1_000_000},
                         num_steps_sampled_before_learning_starts=10_000, train_batch_size_per_learner=100,
                         actor_lr=1e-3, critic_lr=1e-3, exploration_noise="gaussian",
                         exploration_noise_sigma=0.1),
        # SB3's train_freq=(1, "episode"): sample a whole episode, then as many updates.
        "env_runners": dict(rollout_fragment_length=1, batch_mode="complete_episodes"),
        "hiddens": [400, 300],
    },
}


def apply_preset(config: TD3Config, name: str) -> TD3Config:
    """Set the authors' hyperparameters for `name` (a key of PRESETS) on `config`."""
    if name not in PRESETS:
        raise ValueError(f"unknown TD3 preset {name!r}; allowed: {', '.join(PRESETS)}")
    preset = PRESETS[name]
    hiddens = preset["hiddens"]
    model_config = {**(config.model_config or {}), "actor_hiddens": hiddens, "critic_hiddens": hiddens}
    return (
        config.training(**preset["training"])
        .env_runners(**preset["env_runners"])
        .rl_module(model_config=model_config)
    )
