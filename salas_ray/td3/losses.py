"""TD3's two losses as plain functions (Fujimoto et al. 2018, Algorithm 1).

Kept free of RLlib so each line can be checked against a hand computation in the tests.
"""

from __future__ import annotations

from typing import Optional, Tuple

import torch

from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule


def smoothed_target_actions(
    module: TD3TorchRLModule,
    next_obs: torch.Tensor,
    *,
    policy_noise: float,
    noise_clip: float,
    generator: Optional[torch.Generator] = None,
) -> torch.Tensor:
    """Target policy smoothing: mu'(s') + clip(N(0, sigma), -c, c), clipped to the action box."""
    next_actions = module.target_actor(next_obs)
    noise = torch.randn(
        next_actions.shape, generator=generator, device=next_actions.device, dtype=next_actions.dtype
    )
    noise = (noise * policy_noise).clamp(-noise_clip, noise_clip)
    return (next_actions + noise).clamp(-1.0, 1.0)


def critic_targets(
    module: TD3TorchRLModule,
    rewards: torch.Tensor,
    next_obs: torch.Tensor,
    terminateds: torch.Tensor,
    *,
    gamma: float,
    policy_noise: float,
    noise_clip: float,
    generator: Optional[torch.Generator] = None,
) -> torch.Tensor:
    """y = r + gamma * (1 - terminated) * min_i Q'_i(s', a~'): clipped double-Q.

    Truncated transitions bootstrap (only `terminateds` cuts the return).
    """
    with torch.no_grad():
        next_actions = smoothed_target_actions(
            module, next_obs, policy_noise=policy_noise, noise_clip=noise_clip, generator=generator
        )
        next_q = module.target_critic(next_obs, next_actions).min(dim=0).values
        return rewards + gamma * (1.0 - terminateds) * next_q


def critic_loss(
    module: TD3TorchRLModule,
    obs: torch.Tensor,
    actions: torch.Tensor,
    targets: torch.Tensor,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Sum over the twin critics of the mean squared TD error; also returns Q (2, B)."""
    q = module.critic(obs, actions)
    loss = ((q - targets.unsqueeze(0)) ** 2).mean(dim=1).sum()
    return loss, q


def actor_loss(module: TD3TorchRLModule, obs: torch.Tensor) -> torch.Tensor:
    """-mean Q_1(s, mu(s)): the deterministic policy gradient through the first critic."""
    return -module.critic.q1_value(obs, module.actor(obs)).mean()
