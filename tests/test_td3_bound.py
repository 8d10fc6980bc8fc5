"""benchmarks/speed/td3_bound.py's accounting: a recorded fused update splits into exactly the
matmuls and Adam calls exact TD3 needs, and replaying a kind re-runs those calls (so the bound it
prints times what it says). No Ray; about a second."""

from __future__ import annotations

import torch

from benchmarks.speed import td3_bound


def _counts(hidden_layers: int = 2):
    """Matmuls per (critic step, actor step) for [256] * hidden_layers MLPs with narrow inputs and
    outputs: (big, small) each, derived from the layers, not from the code under test."""
    hidden_products = hidden_layers - 1  # the 256 -> 256 layers
    forward = (hidden_products, 2)  # the input and output layers are small
    # Weight and input grads of the hidden layers; the output layer's two and the input layer's
    # weight grad are small.
    params_backward = (2 * hidden_products, 3)
    input_backward = (hidden_products, 2)  # input grads only (Q_1 w.r.t. the actor's action)
    # Critic step: the target actor's and the two target critics' forwards, then each critic's
    # forward and backward. Actor step: the actor's and Q_1's forwards, Q_1's input backward,
    # the actor's backward.
    critic_step = tuple(5 * f + 2 * b for f, b in zip(forward, params_backward))
    actor_step = tuple(2 * f + i + b for f, i, b in zip(forward, input_backward, params_backward))
    return critic_step, actor_step


def test_a_recorded_update_is_the_matmuls_and_adam_calls_exact_td3_needs():
    _, calls = td3_bound.record_updates(obs_dim=10, act_dim=2)
    kinds = td3_bound.classify(calls)
    (critic_big, critic_small), (actor_big, actor_small) = _counts()
    # Two updates: two critic steps and one delayed actor step.
    assert len(kinds["big matmuls"]) == 2 * critic_big + actor_big == 23
    assert len(kinds["small matmuls"]) == 2 * critic_small + actor_small == 41
    assert len(kinds["adam"]) == 2 * 2 + 1  # each critic's own step, then the actor's
    for func, args, _ in kinds["big matmuls"]:
        assert min(td3_bound._matmul_dims(func, args)) >= td3_bound.BIG
    assert kinds["rest"] and not any(f.__name__.split(".")[0] in ("mm", "addmm", "_fused_adam_")
                                     for f, _, _ in kinds["rest"])


def test_replaying_a_kind_reruns_its_calls_on_the_updates_own_buffers():
    _, calls = td3_bound.record_updates(obs_dim=10, act_dim=2)
    big = td3_bound.classify(calls)["big matmuls"]
    func, args, kwargs = big[0]
    out = kwargs["out"]
    assert td3_bound.make_replay(big)(2) == 2  # one replay = two updates' calls
    out.zero_()
    td3_bound.make_replay(big[:1])(2)
    assert out.abs().sum() > 0  # the recorded call wrote into the update's buffer again
    with torch.no_grad():
        expected = func(*args, **{**kwargs, "out": torch.empty_like(out)})
    assert torch.equal(out, expected)
