"""TD3Config: defaults and validate() errors that name the offending setting."""

import gymnasium as gym
import numpy as np
import pytest

from salas_ray.td3 import TD3Config

OBS = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


def _base():
    return TD3Config().environment(observation_space=OBS, action_space=ACT)


def test_defaults_are_fujimotos():
    c = TD3Config()
    assert (c.gamma, c.tau, c.policy_delay, c.policy_noise, c.target_noise_clip) == (0.99, 0.005, 2, 0.2, 0.5)
    assert (c.exploration_noise, c.exploration_noise_sigma) == ("gaussian", 0.1)
    assert c.num_steps_sampled_before_learning_starts == 25_000
    assert c.train_batch_size_per_learner == 256
    assert c.gradient_steps_per_env_step == 1.0
    assert c.evaluation_config == {"explore": False}
    c.training(training_intensity=512)
    assert c.gradient_steps_per_env_step == 2.0
    # replay_buffer_config merges.
    c.training(replay_buffer_config={"capacity": 10})
    assert c.replay_buffer_config == {"capacity": 10}
    _base().validate()  # the defaults validate


@pytest.mark.parametrize("change,match", [
    (lambda c: c.training(policy_delay=0), "policy_delay"),
    (lambda c: c.training(policy_delay=1.5), "policy_delay"),
    (lambda c: c.training(target_noise_clip=-0.1), "target_noise_clip"),
    (lambda c: c.training(policy_noise=-1.0), "policy_noise"),
    (lambda c: c.training(tau=0.0), "tau"),
    (lambda c: c.training(tau=1.5), "tau"),
    (lambda c: c.training(actor_lr=0.0), "actor_lr"),
    (lambda c: c.training(exploration_noise="pink"), "exploration_noise"),
    (lambda c: c.training(exploration_noise_sigma=-0.1), "exploration_noise_sigma"),
    (lambda c: c.training(train_batch_size_per_learner=512, replay_buffer_config={"capacity": 100}),
     r"train_batch_size_per_learner \(512\) is larger than the replay buffer \(100\)"),
    (lambda c: c.training(replay_buffer_config={"capacity": 0}), r"capacity"),
    (lambda c: c.training(replay_buffer_config={"type": "EpisodeReplayBuffer"}), "replay_buffer_config"),
    (lambda c: c.training(training_intensity=0), "training_intensity"),
    (lambda c: c.training(num_steps_sampled_before_learning_starts=-1), "num_steps_sampled_before_learning_starts"),
    (lambda c: c.learners(num_learners=2), "num_learners"),
    # Settings the TD3 learner would ignore are refused, not silently dropped.
    (lambda c: c.training(grad_clip=1.0), r"grad_clip=1.0 has no effect on TD3"),
    (lambda c: c.training(grad_clip_by="value"), r"grad_clip_by='value' has no effect"),
    (lambda c: c.reporting(log_gradients=True), r"log_gradients=True has no effect"),
    (lambda c: c.training(lr=1e-3), r"lr=0.001 has no effect on TD3 \(TD3 has two optimizers"),
    (lambda c: c.training(num_epochs=4), r"num_epochs=4 has no effect"),
    (lambda c: c.training(minibatch_size=32), r"minibatch_size=32 has no effect"),
])
def test_validate_names_the_bad_setting(change, match):
    config = change(_base())
    with pytest.raises(ValueError, match=match):
        config.validate()


def test_no_seed_means_one_fresh_seed_for_everything(caplog):
    import logging

    config = _base()
    assert config.seed is None
    with caplog.at_level(logging.WARNING, logger="salas_ray.td3.td3"):
        config.validate()
    assert isinstance(config.seed, int) and f"drew seed={config.seed}" in caplog.text
    other = _base()
    other.validate()
    assert other.seed != config.seed  # fresh entropy each time (a 1 in 2**31 clash)
    seeded = _base().debugging(seed=7)
    seeded.validate()
    assert seeded.seed == 7


def test_validate_reports_all_problems_at_once():
    config = _base().training(policy_delay=0, target_noise_clip=-1.0)
    with pytest.raises(ValueError) as err:
        config.validate()
    assert "policy_delay" in str(err.value) and "target_noise_clip" in str(err.value)


def test_validate_rejects_discrete_env():
    with pytest.raises(ValueError, match=r"continuous \(Box\) action space.*CartPole-v1"):
        TD3Config().environment("CartPole-v1").validate()
    # Without an env, validate() does not look at a given action space; the module refuses it.
    from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule

    with pytest.raises(ValueError, match="Box"):
        TD3TorchRLModule(observation_space=OBS, action_space=gym.spaces.Discrete(3), model_config={})


def test_validate_accepts_continuous_gym_env():
    TD3Config().environment("Pendulum-v1").validate()


def test_share_parameters_only_between_equal_modules():
    """td3._share_parameters: the env runner's actor takes the learner's parameters only where
    the two have one layout and the same values; otherwise nothing changes."""
    import torch

    from salas_ray.td3.td3 import _share_parameters

    torch.manual_seed(0)
    source = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    copy = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    copy.load_state_dict(source.state_dict())
    other_values = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))
    other_layout = torch.nn.Sequential(torch.nn.Linear(3, 5), torch.nn.ReLU(), torch.nn.Linear(5, 2))
    for module in (other_values, other_layout):
        before = [p.clone() for p in module.parameters()]
        assert not _share_parameters(module, source)
        assert all(p is not q for p, q in zip(module.parameters(), source.parameters()))
        assert all(torch.equal(p, b) for p, b in zip(module.parameters(), before))
    assert _share_parameters(copy, source)
    assert all(p is q for p, q in zip(copy.parameters(), source.parameters()))
    with torch.no_grad():
        source[0].weight.add_(1.0)  # a learner update is the runner's at once
    assert torch.equal(copy(torch.ones(1, 3)), source(torch.ones(1, 3)))
