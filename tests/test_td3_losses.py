"""TD3's losses and the learner's update schedule, checked against hand computations."""


import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns

from tests.replay_batches import replay_batch

from salas_ray.td3 import TD3Config, losses
from salas_ray.td3.torch.td3_torch_learner import (
    ACTOR_LOSS, CRITIC_LOSS, NUM_ACTOR_UPDATES, NUM_CRITIC_UPDATES,
)
from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule

OBS = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
TINY = {"actor_hiddens": [8], "critic_hiddens": [8], "activation": "relu"}


def _perturb(module: torch.nn.Module, seed: int, scale: float = 0.5):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g) * scale)


@pytest.fixture
def module():
    torch.manual_seed(0)
    m = TD3TorchRLModule(observation_space=OBS, action_space=ACT, model_config=TINY)
    m.make_target_networks()
    _perturb(m.target_actor, 1)
    _perturb(m.target_critic, 2)
    # The targets must really differ from the online nets, or the checks below could not
    # tell which one a loss used.
    assert not torch.allclose(m.target_actor.net[0].weight, m.actor.net[0].weight)
    assert not torch.allclose(m.target_critic.q1[0].weight, m.critic.q1[0].weight)
    return m


@pytest.fixture
def batch():
    g = torch.Generator().manual_seed(3)
    return {
        "obs": torch.randn(4, 3, generator=g),
        "actions": torch.rand(4, 2, generator=g) * 2 - 1,
        "rewards": torch.tensor([0.5, -1.0, 2.0, 0.25]),
        "next_obs": torch.randn(4, 3, generator=g),
        # row 1 terminated; rows 0, 2, 3 not (truncated rows look like this too).
        "terminateds": torch.tensor([0.0, 1.0, 0.0, 0.0]),
    }


def _q(net: torch.nn.Sequential, obs, act):
    return net(torch.cat([obs, act], -1)).squeeze(-1)


def test_module_shapes_and_action_box(module):
    obs = torch.randn(50, 3) * 100  # saturate tanh
    out = module.forward_inference({Columns.OBS: obs})[Columns.ACTIONS]
    assert out.shape == (50, 2)
    assert torch.all(out.abs() <= 1.0)
    assert module.critic(obs, out).shape == (2, 50)
    # q1_value is the first of the twin critics.
    torch.testing.assert_close(module.critic.q1_value(obs, out), module.critic(obs, out)[0])
    # The two critics are independent networks.
    assert not torch.allclose(module.critic(obs, out)[0], module.critic(obs, out)[1])


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_inference_forward_is_the_actors(activation):
    """forward_exploration / forward_inference skip nn.Module's calls for plain layers (and
    run other layers through theirs): the same actions as the actor module, bit for bit."""
    torch.manual_seed(0)
    m = TD3TorchRLModule(observation_space=OBS, action_space=ACT,
                         model_config={"actor_hiddens": [16, 8], "activation": activation})
    obs = torch.randn(7, 3)
    with torch.no_grad():
        want = m.actor(obs)
    for forward in (m.forward_exploration, m.forward_inference):
        assert torch.equal(forward({Columns.OBS: obs})[Columns.ACTIONS], want)
    with torch.no_grad():  # one row (the env runner's case) takes other matmul kernels
        assert torch.equal(m._act(obs[:1]), m.actor(obs[:1]))


def test_critic_targets_match_hand_computation(module, batch):
    gamma, sigma, clip = 0.9, 2.0, 0.5  # large sigma: most noise gets clipped
    y = losses.critic_targets(
        module, batch["rewards"], batch["next_obs"], batch["terminateds"],
        gamma=gamma, policy_noise=sigma, noise_clip=clip, generator=torch.Generator().manual_seed(7),
    )

    g = torch.Generator().manual_seed(7)
    raw = torch.randn(4, 2, generator=g) * sigma
    noise = raw.clamp(-clip, clip)
    assert (raw.abs() > clip).any(), "the test must exercise the noise clip"
    assert (raw.abs() < clip).any(), "and some unclipped noise"
    with torch.no_grad():
        mu_next = torch.tanh(module.target_actor.net(batch["next_obs"]))
        a_next = (mu_next + noise).clamp(-1.0, 1.0)
        q1 = _q(module.target_critic.q1, batch["next_obs"], a_next)
        q2 = _q(module.target_critic.q2, batch["next_obs"], a_next)
        expected = batch["rewards"] + gamma * (1 - batch["terminateds"]) * torch.minimum(q1, q2)
    torch.testing.assert_close(y, expected)

    # The smoothed action is the target actor's, not the online actor's.
    a_tilde = losses.smoothed_target_actions(
        module, batch["next_obs"], policy_noise=sigma, noise_clip=clip,
        generator=torch.Generator().manual_seed(7),
    )
    torch.testing.assert_close(a_tilde, a_next)
    assert torch.all(a_tilde.abs() <= 1.0)

    # Terminated row: y = r exactly. Non-terminated (e.g. truncated) rows bootstrap.
    assert y[1].item() == batch["rewards"][1].item()
    for i in (0, 2, 3):
        assert y[i].item() != pytest.approx(batch["rewards"][i].item(), abs=1e-6)

    # The min of the twin *target* critics, not of the online ones.
    with torch.no_grad():
        q_online = module.critic(batch["next_obs"], a_next).min(0).values
    wrong = batch["rewards"] + gamma * (1 - batch["terminateds"]) * q_online
    assert not torch.allclose(y, wrong)


def test_zero_policy_noise_is_target_actor(module, batch):
    a = losses.smoothed_target_actions(module, batch["next_obs"], policy_noise=0.0, noise_clip=0.5)
    with torch.no_grad():
        torch.testing.assert_close(a, module.target_actor(batch["next_obs"]))


def test_critic_and_actor_loss_match_hand_computation(module, batch):
    y = torch.tensor([1.0, -2.0, 0.5, 3.0])
    loss, q = losses.critic_loss(module, batch["obs"], batch["actions"], y)
    q1 = _q(module.critic.q1, batch["obs"], batch["actions"])
    q2 = _q(module.critic.q2, batch["obs"], batch["actions"])
    torch.testing.assert_close(q, torch.stack([q1, q2]))
    torch.testing.assert_close(loss, ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean())

    a_loss = losses.actor_loss(module, batch["obs"])
    mu = torch.tanh(module.actor.net(batch["obs"]))
    torch.testing.assert_close(a_loss, -_q(module.critic.q1, batch["obs"], mu).mean())
    # Only Q1 drives the actor.
    assert a_loss.item() != pytest.approx(-_q(module.critic.q2, batch["obs"], mu).mean().item())
    # Its gradient reaches the actor.
    a_loss.backward()
    assert module.actor.net[0].weight.grad is not None
    assert module.actor.net[0].weight.grad.abs().sum() > 0


# ----------------------------------------------------------------------------- learner


def _learner_group(policy_delay=2, tau=0.1, B=8, **training):
    config = (
        TD3Config()
        .environment(observation_space=OBS, action_space=ACT)
        .training(
            policy_delay=policy_delay, tau=tau, train_batch_size_per_learner=B,
            actor_lr=1e-2, critic_lr=1e-2, num_steps_sampled_before_learning_starts=0,
            replay_buffer_config={"capacity": 1000}, **training,
        )
        .rl_module(model_config=TINY)
        .debugging(seed=5)
    )
    return config.build_learner_group(spaces={DEFAULT_MODULE_ID: (OBS, ACT)})


def _ma_batch(n, B, seed):
    return replay_batch(n, B, 3, 2, seed)


def _snap(net):
    return [p.detach().clone() for p in net.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b))


def _stats(results):
    r = results[0] if isinstance(results, list) else results
    return {k: (v.peek() if hasattr(v, "peek") else v) for k, v in r[DEFAULT_MODULE_ID].items()}


def test_learner_delayed_actor_and_polyak():
    tau, B = 0.1, 8
    lg = _learner_group(policy_delay=2, tau=tau, B=B)
    try:
        learner = lg._learner
        m = learner.module[DEFAULT_MODULE_ID]
        # Targets start as exact copies.
        assert _same(_snap(m.target_actor), _snap(m.actor))
        assert _same(_snap(m.target_critic), _snap(m.critic))

        history = []
        for call in range(4):
            before = {k: _snap(getattr(m, k)) for k in ("actor", "critic", "target_actor", "target_critic")}
            res = lg.update(batch=_ma_batch(1, B, seed=call))
            after = {k: _snap(getattr(m, k)) for k in before}
            history.append((before, after, _stats(res)))

        for call, (before, after, stats) in enumerate(history):
            n_critic = call + 1
            delayed = n_critic % 2 == 0
            assert not _same(before["critic"], after["critic"]), "the critic steps every update"
            assert _same(before["actor"], after["actor"]) != delayed, f"call {call}: actor steps iff delayed"
            for name in ("actor", "critic"):
                tgt_b, tgt_a, online = before["target_" + name], after["target_" + name], after[name]
                if delayed:
                    for tb, ta, o in zip(tgt_b, tgt_a, online):
                        torch.testing.assert_close(ta, tau * o + (1 - tau) * tb, rtol=1e-6, atol=1e-7)
                    assert not _same(tgt_b, tgt_a)
                else:
                    assert _same(tgt_b, tgt_a), "targets only move on the delayed step"
            assert stats[NUM_CRITIC_UPDATES] == n_critic
            assert stats[NUM_ACTOR_UPDATES] == n_critic // 2
            assert np.isfinite(stats[CRITIC_LOSS])
            if delayed:
                assert ACTOR_LOSS in stats and np.isfinite(stats[ACTOR_LOSS])
    finally:
        lg.shutdown()


@pytest.mark.parametrize("fused", [True, False], ids=["fused", "autograd"])
def test_learner_runs_n_updates_per_call(fused):
    B, n = 8, 5
    lg = _learner_group(policy_delay=2, tau=0.05, B=B, fused_update=fused)
    try:
        learner = lg._learner
        # Record the batch each critic step sees: n consecutive slices of B rows.
        seen = []
        make = learner._make_update_step

        def spying_make(module_id):
            critic_step, actor_step = make(module_id)

            def spy(obs, actions, *rest):
                seen.append(actions.detach().clone())
                return critic_step(obs, actions, *rest)

            return spy, actor_step

        learner._make_update_step = spying_make
        batch = _ma_batch(n, B, seed=11)
        stats = _stats(lg.update(batch=batch))
        assert stats[NUM_CRITIC_UPDATES] == n
        assert stats[NUM_ACTOR_UPDATES] == n // 2
        acts = torch.from_numpy(batch.policy_batches[DEFAULT_MODULE_ID][Columns.ACTIONS])
        assert len(seen) == n
        for i, a in enumerate(seen):
            torch.testing.assert_close(a, acts[i * B:(i + 1) * B])
        # A second call continues the delay count (5 + 5 = 10 critic steps -> 5 actor steps).
        stats = _stats(lg.update(batch=_ma_batch(n, B, seed=12)))
        assert stats[NUM_CRITIC_UPDATES] == 2 * n
        assert stats[NUM_ACTOR_UPDATES] == n
        with pytest.raises(Exception, match="fewer than one batch"):
            lg.update(batch=_ma_batch(1, B - 1, seed=13))
    finally:
        lg.shutdown()


def _losses_after_updates(n=4, B=64, **training):
    """critic and actor losses of n updates of [256, 256] nets on one fixed batch."""
    hid = {"actor_hiddens": [256, 256], "critic_hiddens": [256, 256], "activation": "relu"}
    config = (
        TD3Config()
        .environment(observation_space=OBS, action_space=ACT)
        .training(train_batch_size_per_learner=B, num_steps_sampled_before_learning_starts=0,
                  replay_buffer_config={"capacity": 1000}, policy_delay=1, **training)
        .rl_module(model_config=hid)
        .debugging(seed=5)
    )
    group = config.build_learner_group(spaces={DEFAULT_MODULE_ID: (OBS, ACT)})
    try:
        stats = _stats(group.update(batch=_ma_batch(n, B, seed=11)))
        return np.array([stats[CRITIC_LOSS], stats[ACTOR_LOSS]])
    finally:
        group.shutdown()


@pytest.mark.slow
def test_opt_in_numerics_agree_with_fp32():
    """bf16 hidden matmuls and the torch.compile'd update are opt-ins (SPEC section 8): they run
    here in CI and must give the fp32 losses, exactly up to float noise (compiled) or within
    bf16's ~3 significant digits (bf16)."""
    torch.set_num_threads(1)
    fp32 = _losses_after_updates()
    assert np.all(np.isfinite(fp32)) and fp32[0] > 0
    bf16 = _losses_after_updates(bf16_matmul=True)
    np.testing.assert_allclose(bf16, fp32, rtol=2e-2)
    assert not np.array_equal(bf16, fp32)  # the bf16 path really ran
    compiled = _losses_after_updates(torch_compile_update=True)
    np.testing.assert_allclose(compiled, fp32, rtol=1e-4)
