"""The fused TD3 update (hand-written backward passes) against autograd: bit for bit."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from ray.rllib.core import DEFAULT_MODULE_ID

from tests.replay_batches import replay_batch

from salas_ray.td3 import TD3Config
from salas_ray.td3.torch import fused_update
from salas_ray.td3.torch.fused_update import FusedTD3Update, _AdamKernel, _MLP
from salas_ray.td3.torch.td3_torch_learner import CRITIC_LOSS, Q_MEAN, ACTOR_LOSS, use_fused_update
from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule, mlp

OBS = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
HIDDENS = {"actor_hiddens": [32, 24], "critic_hiddens": [40, 16, 24], "activation": "relu"}


def test_mlp_backward_is_autograds():
    """Forward output, weight, bias and input gradients of an MLP with uneven widths."""
    torch.manual_seed(0)
    net = mlp(6, [20, 12, 9], 2, "relu")
    x = torch.randn(17, 6)
    grad_out = torch.randn(17, 2)

    x_ref = x.clone().requires_grad_(True)
    out_ref = net(x_ref)
    out_ref.backward(grad_out)

    fused = _MLP(net, 17, backward="params")
    with torch.no_grad():
        out = fused.forward(x)
        assert torch.equal(out, out_ref.detach())
        assert fused.backward(grad_out) is None
        for p, g in zip(net.parameters(), fused.grads):
            assert torch.equal(g, p.grad), "a parameter gradient differs from autograd's"
        only_input = _MLP(net, 17, backward="input")
        only_input.forward(x)
        grad_x = only_input.backward(grad_out)
        assert torch.equal(grad_x, x_ref.grad)
    with pytest.raises(ValueError, match="backward must be None, 'input' or 'params'"):
        _MLP(net, 17, backward="both")


def _batch(n, B, seed):
    return replay_batch(n, B, 5, 3, seed)


def _learner_group(B=16, model=HIDDENS, **training):
    config = (
        TD3Config()
        .environment(observation_space=OBS, action_space=ACT)
        .training(train_batch_size_per_learner=B, num_steps_sampled_before_learning_starts=0,
                  replay_buffer_config={"capacity": 1000}, actor_lr=3e-3, critic_lr=3e-3, **training)
        .rl_module(model_config=model)
        .debugging(seed=7)
    )
    return config.build_learner_group(spaces={DEFAULT_MODULE_ID: (OBS, ACT)})


def _everything(learner):
    """Every network's weights and every optimizer state tensor, flattened to one list."""
    tensors = [t.detach().clone() for t in learner.module[DEFAULT_MODULE_ID].state_dict().values()]
    for opt in learner._named_optimizers.values():
        for state in opt.state.values():
            tensors += [state[k].clone() for k in ("step", "exp_avg", "exp_avg_sq")]
    return tensors


def _stats(results):
    r = results[0] if isinstance(results, list) else results
    return {k: r[DEFAULT_MODULE_ID][k].peek() for k in (CRITIC_LOSS, Q_MEAN, ACTOR_LOSS)}


def _train(group, calls, n=5, B=16, seed=0):
    return [_stats(group.update(batch=_batch(n, B, seed=seed + c))) for c in range(calls)]


#: Actor and critics of one width: every network's hidden buffers are one set (FusedTD3Update).
SAME_WIDTHS = {"actor_hiddens": [32, 32], "critic_hiddens": [32, 32], "activation": "relu"}


@pytest.mark.parametrize("B, model", [
    (16, HIDDENS),
    (24, HIDDENS),  # 24: the loss gradient's 1/B is not a power of two
    (16, SAME_WIDTHS),
])
def test_fused_learner_is_bit_identical_to_autograd(B, model):
    fused, plain = _learner_group(B, model, fused_update=True), _learner_group(B, model, fused_update=False)
    try:
        module = fused._learner.module[DEFAULT_MODULE_ID]
        assert use_fused_update(fused._learner.config, module, torch.device("cpu"))
        assert not use_fused_update(plain._learner.config, module, torch.device("cpu"))
        initial = _everything(fused._learner)
        assert all(torch.equal(a, b) for a, b in zip(initial, _everything(plain._learner)))
        stats_fused, stats_plain = _train(fused, 3, B=B), _train(plain, 3, B=B)
        assert stats_fused == stats_plain  # losses and Q means, exactly
        after_fused, after_plain = _everything(fused._learner), _everything(plain._learner)
        assert len(after_fused) == len(after_plain) > 20  # weights and Adam state of every network
        assert all(torch.equal(a, b) for a, b in zip(after_fused, after_plain))
        assert not torch.equal(after_fused[0], initial[0])  # it really trained
        if model is SAME_WIDTHS:  # the case where the networks' buffers are shared
            update = fused._learner._update_steps[DEFAULT_MODULE_ID][0].__self__
            hidden = update.q[0].outs[0]
            assert all(net.outs[0] is hidden for net in (update.q[1], update.actor, update.target_actor,
                                                         *update.target_q))
            assert update.q1_of_actor.outs[0] is not hidden and update.q1_of_actor.outs[0] is not update.actor.outs[0]
            assert update.q[1].grads[2] is update.q[0].grads[2] is update.actor.grads[2]
    finally:
        fused.shutdown()
        plain.shutdown()


def test_shared_buffers_change_no_value():
    """share_buffers=False (one set of buffers per network: the benchmark's reference) and the
    default (one set for all) leave the same weights and Adam state, bit for bit."""
    torch.manual_seed(3)
    base = TD3TorchRLModule(observation_space=OBS, action_space=ACT, model_config=SAME_WIDTHS)
    base.make_target_networks()
    states = []
    for share in (True, False):
        module = copy.deepcopy(base)
        actor_opt = torch.optim.Adam(module.actor.parameters(), lr=3e-3, fused=True)
        critic_opt = torch.optim.Adam(module.critic.parameters(), lr=3e-3, fused=True)
        update = FusedTD3Update(module, 16, actor_opt=actor_opt, critic_opt=critic_opt, gamma=0.99, tau=0.05,
                                policy_noise=0.2, noise_clip=0.5, generator=torch.Generator().manual_seed(1),
                                share_buffers=share)
        assert (update.q[1].outs[0] is update.q[0].outs[0]) is share
        g = torch.Generator().manual_seed(2)
        for i in range(6):
            obs, next_obs = torch.randn(16, 5, generator=g), torch.randn(16, 5, generator=g)
            actions, rewards = torch.rand(16, 3, generator=g) * 2 - 1, torch.randn(16, generator=g)
            update.critic_step(obs, actions, rewards, next_obs, (torch.rand(16, generator=g) < 0.1).float())
            if i % 2:
                update.actor_step(obs)
        states.append([t.clone() for t in module.state_dict().values()]
                      + [s[k].clone() for opt in (actor_opt, critic_opt) for s in opt.state.values()
                         for k in ("step", "exp_avg", "exp_avg_sq")])
    assert len(states[0]) == len(states[1]) > 20
    assert all(torch.equal(a, b) for a, b in zip(*states))
    assert not torch.equal(states[0][0], base.state_dict()[next(iter(base.state_dict()))])  # it trained


def test_fused_update_continues_exactly_after_set_state():
    """A state loaded into a learner that already ran fused updates (new optimizer state
    tensors, weights copied in place) is what its next updates start from."""
    a, b = _learner_group(), _learner_group()
    try:
        _train(a, 2)
        state = a._learner.get_state()
        reference = _train(a, 2, seed=10)
        _train(b, 1, seed=99)  # b's fused update and Adam kernel now hold b's own state
        b._learner.set_state(state)
        assert _train(b, 2, seed=10) == reference
        assert all(torch.equal(x, y) for x, y in zip(_everything(a._learner), _everything(b._learner)))
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("model, training, fused", [
    (HIDDENS, {}, True),
    (HIDDENS, {"fused_update": False}, False),
    ({**HIDDENS, "activation": "tanh"}, {}, False),
    (HIDDENS, {"bf16_matmul": True}, False),
    (HIDDENS, {"torch_compile_update": True}, False),
])
def test_fused_update_applies_only_where_it_is_exact(model, training, fused):
    config = TD3Config().training(**training)
    torch.manual_seed(0)
    module = TD3TorchRLModule(observation_space=OBS, action_space=ACT, model_config=model)
    module.make_target_networks()
    assert use_fused_update(config, module, torch.device("cpu")) is fused
    assert fused_update.supports(module) is (model["activation"] == "relu")
    if not fused_update.supports(module):
        with pytest.raises(ValueError, match="plain fp32 Linear/ReLU"):
            FusedTD3Update(module, 8, actor_opt=None, critic_opt=None, gamma=0.99, tau=0.005,
                           policy_noise=0.2, noise_clip=0.5, generator=torch.Generator())


def test_fused_update_value_is_checked():
    with pytest.raises(ValueError, match="fused_update must be True or False"):
        TD3Config().environment("Pendulum-v1").training(fused_update="yes").validate()


def _adam_pair():
    torch.manual_seed(1)
    params = [torch.nn.Parameter(torch.randn(7, 5)), torch.nn.Parameter(torch.randn(5))]
    twins = [torch.nn.Parameter(p.detach().clone()) for p in params]
    return (params, torch.optim.Adam(params, lr=1e-2, fused=True)), (twins, torch.optim.Adam(twins, lr=1e-2, fused=True))


def test_adam_kernel_is_optimizer_step():
    """Same parameters and state as Adam.step(), through an lr change and a loaded state."""
    (params, opt), (twins, twin_opt) = _adam_pair()
    grads = [torch.empty_like(p) for p in twins]
    kernel = _AdamKernel(twin_opt, grads)
    g = torch.Generator().manual_seed(2)
    saved = None
    for step in range(8):
        new = [torch.randn(p.shape, generator=g) for p in params]
        for p, n in zip(params, new):
            p.grad = n.clone()
        for buf, n in zip(grads, new):
            buf.copy_(n)
        if step == 3:
            for o in (opt, twin_opt):
                o.param_groups[0]["lr"] = 3e-3  # e.g. an RLlib lr schedule
            saved = copy.deepcopy(opt.state_dict())  # (state_dict() holds the live tensors)
        if step == 4:
            for o in (opt, twin_opt):
                o.param_groups[0]["lr"] = 5e-3
        if step == 5:  # both load the state saved at step 3: new state tensors and param groups, lr 3e-3
            opt.load_state_dict(copy.deepcopy(saved))
            twin_opt.load_state_dict(copy.deepcopy(saved))
        opt.step()
        kernel.step()
        assert all(torch.equal(p, t) for p, t in zip(params, twins)), f"step {step}"
        for p, t in zip(params, twins):
            for key in ("step", "exp_avg", "exp_avg_sq"):
                assert torch.equal(opt.state[p][key], twin_opt.state[t][key])
    assert kernel._state is not None  # the kernel path ran (not only optimizer.step())


def test_adam_kernels_over_parts_of_a_group_are_its_step():
    """Two kernels over the two halves of one optimizer's parameters (the critics' Adam steps,
    each after its own backward) leave what one Adam.step() over the group leaves."""
    (params, opt), (twins, twin_opt) = _adam_pair()
    grads = [torch.empty_like(p) for p in twins]
    half = len(twins) // 2
    kernels = [_AdamKernel(twin_opt, grads[:half], params=twins[:half]),
               _AdamKernel(twin_opt, grads[half:], params=twins[half:])]
    g = torch.Generator().manual_seed(5)
    for _ in range(4):
        for p, buf in zip(params, grads):
            p.grad = torch.randn(p.shape, generator=g)
            buf.copy_(p.grad)
        opt.step()
        for kernel in reversed(kernels):  # the order of the parts does not matter
            kernel.step()
    assert all(torch.equal(p, t) for p, t in zip(params, twins))
    for p, t in zip(params, twins):
        for key in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(opt.state[p][key], twin_opt.state[t][key])
    with pytest.raises(ValueError, match="parameters of the optimizer's group"):
        _AdamKernel(twin_opt, grads[:1], params=[torch.nn.Parameter(torch.zeros(2))])


def test_adam_kernel_refuses_other_optimizers():
    params = [torch.nn.Parameter(torch.randn(3))]
    with pytest.raises(ValueError, match="fused, non-amsgrad"):
        _AdamKernel(torch.optim.Adam(params, lr=1e-3), [torch.empty(3)])  # not fused
    with pytest.raises(ValueError, match="fused, non-amsgrad"):
        _AdamKernel(torch.optim.Adam(params, lr=1e-3, fused=True, amsgrad=True), [torch.empty(3)])


def _flat(tree, prefix=()):
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _flat(value, prefix + (key,))
        else:
            yield prefix + (key,), value.peek() if hasattr(value, "peek") else value


def test_update_from_columns_logs_what_learner_update_logs():
    """The lean local path keeps its sums and last values and logs them once: after the reduce,
    every learner metric (steps trained, mean batch size, losses, counters, weights seq no, lr)
    has the value RLlib's own Learner.update path gives it, for calls of different sizes."""
    lean, stock = _learner_group(), _learner_group()
    try:
        sizes = [1, 3, 2, 1]  # updates per call (policy_delay 2: the last call has no actor step)
        for call, n in enumerate(sizes):
            batch = _batch(n, 16, seed=call)
            timesteps = {"num_env_steps_sampled_lifetime": 100 * (call + 1)}
            columns = {k: np.asarray(v) for k, v in batch.policy_batches[DEFAULT_MODULE_ID].items()}
            lean._learner.update_from_columns(DEFAULT_MODULE_ID, columns, timesteps)
            stock._learner.update(batch=batch, timesteps=timesteps, _no_metrics_reduce=True)
        lean._learner.log_unlogged_metrics()
        got = dict(_flat(lean._learner.metrics.reduce()))
        want = dict(_flat(stock._learner.metrics.reduce()))
        assert got.keys() == want.keys()
        compared = 0
        for key, value in want.items():
            if "throughput" in key[-1] or "timer" in key[-1] or key[-1] == "learner_connector":
                continue
            compared += 1
            assert got[key] == pytest.approx(value, rel=1e-6), key
        assert compared >= 12
        assert got[(DEFAULT_MODULE_ID, "module_train_batch_size_mean")] == 16 * sum(sizes) / len(sizes)
        assert got[("__all_modules__", "num_env_steps_trained")] == 16 * sum(sizes)
        lean._learner.log_unlogged_metrics()  # nothing left to log: a no-op
    finally:
        lean.shutdown()
        stock.shutdown()


ONEDNN = pytest.mark.skipif(not fused_update.onednn_available(), reason="this torch has no oneDNN")


@ONEDNN
def test_mlp_onednn_kernels_close_to_autograd_and_reproducible():
    """oneDNN for the wide layers only; the results round differently from autograd's MKL
    kernels, by fp32 rounding, and are the same on every call with the same operands."""
    torch.manual_seed(0)
    net = mlp(6, [64, 40, 9], 2, "relu")
    x, grad_out = torch.randn(33, 6), torch.randn(33, 2)
    x_ref = x.clone().requires_grad_(True)
    out_ref = net(x_ref)
    out_ref.backward(grad_out)

    fused = _MLP(net, 33, backward="params", kernels="onednn")
    assert fused.onednn == [True, True, False, False]  # 64 and 40 wide: oneDNN; 9 and 2: MKL
    buffers = list(fused.grads)
    with torch.no_grad():
        runs = []
        for _ in range(2):
            out = fused.forward(x).clone()
            fused.backward(grad_out)
            runs.append([out] + [g.clone() for g in fused.grads])
        assert all(a is b for a, b in zip(fused.grads, buffers)), "the optimizer reads these very buffers"
        assert all(torch.equal(a, b) for a, b in zip(*runs)), "the same operands gave other results"
        torch.testing.assert_close(runs[0][0], out_ref.detach(), rtol=1e-5, atol=1e-5)
        for g, p in zip(runs[0][1:], net.parameters()):
            torch.testing.assert_close(g, p.grad, rtol=1e-5, atol=1e-5)
        only_input = _MLP(net, 33, backward="input", kernels="onednn")
        only_input.forward(x)
        torch.testing.assert_close(only_input.backward(grad_out), x_ref.grad, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="kernels must be one of"):
        _MLP(net, 33, backward="params", kernels="blas")


WIDE = {"actor_hiddens": [64, 64], "critic_hiddens": [64, 64], "activation": "relu"}


def _max_relative_gap(a, b):
    return max(float((x - y).abs().max() / y.abs().max().clamp_min(1e-12)) for x, y in zip(a, b))


@ONEDNN
def test_fused_learner_onednn_stays_within_rounding_of_autograd():
    """15 updates (3 learner calls of 5) with oneDNN's kernels: every weight and Adam state
    within 1e-4 of autograd's (relative to the tensor's largest entry), and bit-identical
    between two learners of the same seed."""
    groups = [_learner_group(32, WIDE, matmul_kernels="onednn") for _ in range(2)]
    plain = _learner_group(32, WIDE, fused_update=False)
    try:
        assert groups[0]._learner.config.matmul_kernels == "onednn"
        results = [_train(g, 3, B=32) for g in (*groups, plain)]
        assert results[0] == results[1]
        a, b, ref = (_everything(g._learner) for g in (*groups, plain))
        assert all(torch.equal(x, y) for x, y in zip(a, b)), "the same seed learned other weights"
        gap = _max_relative_gap(a, ref)
        assert 0 < gap < 1e-4, f"oneDNN's update is {gap:.2e} away from autograd's"
    finally:
        for g in (*groups, plain):
            g.shutdown()


def test_matmul_kernels_value_is_checked():
    with pytest.raises(ValueError, match=r"matmul_kernels must be one of \('mkl', 'onednn'\)"):
        TD3Config().environment("Pendulum-v1").training(matmul_kernels="openblas").validate()
