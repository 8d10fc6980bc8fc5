"""TD3's update with hand-written backward passes: the same arithmetic as autograd, fewer ops.

A TD3 update on [256, 256] ReLU MLPs is ~30 matmuls and ~120 elementwise ops. Through autograd,
on one CPU core, about 40% of it is not the matmuls: graph nodes, saved tensors, fresh output
and gradient tensors, the engine's queue, Adam's Python. Here each layer's forward and backward
is written out with `out=` into buffers allocated once, so an update is little more than its
kernels: 1.2-1.35x the autograd update on the bare loop (benchmarks/speed/td3_throughput.py prints
both floors). What is left is kernels, not Python: the same passes under TorchScript ran 1.01x.

Of those kernels' time, the matmuls ran about a fifth slower inside the update than on operands
already in cache. So the update keeps its working set small: every network's hidden activations,
their gradients and the hidden layers' parameter gradients live in one set of buffers (only the
actor's objective keeps its own), which the order of the work allows: each critic's forward,
backward and Adam step before the other's, the actor's after both. The bare update ran 1.03-1.12x
as fast as with one set of buffers per network (`share_buffers=False`; td3_throughput's paired
floors, docs/results/td3_throughput_shared_buffers), with the same values.

Exactness: every kernel is the one autograd would run, on the same operands in the same order
(addmm forward, `mm` for the input and weight gradients in autograd's layouts, `sum` for the
bias, `threshold_backward` for ReLU, `tanh_backward`, the same loss expressions; Adam per
parameter, as Adam is elementwise), so the
weights after any number of updates are bit-identical to `losses.py` + `loss.backward()`
(tests/test_td3_fused_update.py). Only plain ReLU MLPs in fp32 take this path; other
activations, bf16 matmuls and torch.compile keep the autograd one.

With `kernels="onednn"` the wide layers' matmuls (forward with its ReLU, and both gradients) run
in oneDNN's fp32 matmul instead of MKL's: the same products, rounded by other kernels, so the
weights stay within fp32 rounding of autograd's (1e-4 relative after 15 updates in the test) and
are reproducible from the seed, but not bit-identical to autograd's.
"""

from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import torch
from torch import nn

from salas_ray.td3.torch.td3_torch_rl_module import HiddenLinear, TD3TorchRLModule

_threshold_backward = torch.ops.aten.threshold_backward.grad_input
_tanh_backward = torch.ops.aten.tanh_backward.grad_input

#: The matmul kernels of the update (TD3Config.matmul_kernels): "mkl", the ones autograd runs
#: (torch's addmm and mm, i.e. MKL's sgemm), or "onednn", oneDNN's fp32 matmul. MKL picks its
#: kernels by the CPU's vendor (generic ones on a CPU that is not Intel's: half the speed on this
#: project's AMD EPYC, salas_ray/mkl_kernels.py); oneDNN picks them by the instruction set, in
#: every process that imports torch, with no preload and no environment to set.
MATMUL_KERNELS = ("mkl", "onednn")
#: oneDNN only for layers at least this wide: below it (a critic's 256 -> 1, an actor's 256 ->
#: act_dim) its call costs more than MKL's small-matrix path (2.7x on 256 -> 1 here).
ONEDNN_MIN_OUT = 32


def _linear_onednn(x: torch.Tensor, weight: torch.Tensor, bias: Optional[torch.Tensor], relu: bool = False):
    """x @ weight.T (+ bias) (then ReLU) in oneDNN's fp32 matmul; x and weight may be transposed views."""
    return torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu" if relu else "none", [None], "")


def onednn_available() -> bool:
    """Whether this torch has oneDNN's fp32 linear (x86 and aarch64 CPU builds do)."""
    return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")


def supports(module: TD3TorchRLModule) -> bool:
    """Whether every network of `module` is Linear -> ReLU -> ... -> Linear in fp32."""
    nets = [module.actor.net, module.critic.q1, module.critic.q2]
    return all(_is_plain_relu_mlp(net) for net in nets)


def _is_plain_relu_mlp(net: nn.Module) -> bool:
    if not isinstance(net, nn.Sequential) or len(net) % 2 != 1:
        return False
    for i, layer in enumerate(net):
        if i % 2 == 0:
            if type(layer) not in (nn.Linear, HiddenLinear) or layer.bias is None:
                return False
            if getattr(layer, "compute_dtype", None) is not None or layer.weight.dtype != torch.float32:
                return False
        elif type(layer) is not nn.ReLU:
            return False
    return True


def _reused(own: List[torch.Tensor], theirs: List[torch.Tensor]) -> List[torch.Tensor]:
    """`own`, where `theirs` holds a buffer of the same shape at the same place: that buffer instead."""
    return [theirs[i] if i < len(theirs) and theirs[i].shape == b.shape else b for i, b in enumerate(own)]


class _MLP:
    """One Linear/ReLU MLP at a fixed batch size: its forward keeps what its backward reads.

    `forward(x)` returns the output buffer (valid until the next forward). What `backward(g)`
    computes is fixed when the MLP is made: `backward="params"` writes the parameter gradients
    into `grads` (one buffer per parameter, in `parameters()` order); `backward="input"` returns
    the gradient w.r.t. the input (and computes no parameter gradient); None: forward only.
    `share`: an MLP whose hidden buffers (activations, their gradients, parameter gradients of
    the same shape) this one reuses, for two MLPs whose values are never live at once.
    """

    def __init__(self, net: nn.Sequential, batch: int, backward: Optional[str], kernels: str = "mkl",
                 share: Optional["_MLP"] = None):
        if backward not in (None, "input", "params"):
            raise ValueError(f"backward must be None, 'input' or 'params', got {backward!r}")
        if kernels not in MATMUL_KERNELS:
            raise ValueError(f"kernels must be one of {MATMUL_KERNELS}, got {kernels!r}")
        self.linears: List[nn.Linear] = [layer for layer in net if isinstance(layer, nn.Linear)]
        # Which layers' three matmuls (forward, weight and input gradients) run in oneDNN.
        self.onednn = [kernels == "onednn" and layer.out_features >= ONEDNN_MIN_OUT for layer in self.linears]
        # Parameters are updated in place (Adam, load_state_dict), so views of them stay current.
        self.biases = [layer.bias for layer in self.linears]
        self.weights = [layer.weight for layer in self.linears]
        self.weights_t = [layer.weight.t() for layer in self.linears]
        # Parameters in `parameters()` order: what `grads` holds the gradients of.
        self.params = [p for layer in self.linears for p in (layer.weight, layer.bias)]
        # Hidden activations (and their gradients) may live in another MLP's buffers when the
        # two never hold live values at once: a smaller working set, the same arithmetic.
        share = share if share is not None and kernels == "mkl" and not any(share.onednn) else None
        self.outs = [torch.empty(batch, layer.out_features) for layer in self.linears]
        if share is not None:  # the last layer's out stays its own
            self.outs[:-1] = _reused(self.outs[:-1], share.outs[:-1])
        self.input: Optional[torch.Tensor] = None
        self.param_grads = backward == "params"
        if self.param_grads:
            self.grads = [torch.empty_like(p) for p in self.params]
            if share is not None and share.param_grads:
                self.grads = _reused(self.grads, share.grads)
        if backward == "input":
            self.grad_input = torch.empty(batch, self.linears[0].in_features)
        if backward is not None:
            self.grad_outs = [torch.empty(batch, layer.out_features) for layer in self.linears]
            if share is not None and hasattr(share, "grad_outs"):
                self.grad_outs[:-1] = _reused(self.grad_outs[:-1], share.grad_outs[:-1])
            self.grad_outs_t = [g.t() for g in self.grad_outs]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.input = x
        outs = self.outs
        last = len(outs) - 1
        for i in range(last):
            if self.onednn[i]:  # oneDNN writes a fresh tensor: it becomes the layer's out buffer
                x = outs[i] = _linear_onednn(x, self.weights[i], self.biases[i], relu=True)
            else:
                x = torch.addmm(self.biases[i], x, self.weights_t[i], out=outs[i]).relu_()
        if self.onednn[last]:
            outs[last] = _linear_onednn(x, self.weights[last], self.biases[last])
            return outs[last]
        return torch.addmm(self.biases[last], x, self.weights_t[last], out=outs[last])

    def backward(self, grad_out: torch.Tensor) -> Optional[torch.Tensor]:
        """Backward from d loss / d output (B, out); the activations are the last forward's."""
        g, g_t = grad_out, grad_out.t()
        outs = self.outs
        for i in range(len(outs) - 1, -1, -1):
            x = outs[i - 1] if i > 0 else self.input
            onednn = self.onednn[i]
            if self.param_grads:
                # autograd's addmm backward for a weight used as weight.t(): grad_out^T @ input.
                if onednn:  # into the buffer the optimizer reads as the weight's .grad
                    # oneDNN copies a transposed input (not a transposed weight) first: transpose
                    # the narrower of the two batch-major operands (the input layer's x).
                    if x.shape[1] < g.shape[1]:
                        self.grads[2 * i].copy_(_linear_onednn(x.t(), g_t, None).t())
                    else:
                        self.grads[2 * i].copy_(_linear_onednn(g_t, x.t(), None))
                else:
                    torch.mm(g_t, x, out=self.grads[2 * i])
                torch.sum(g, 0, out=self.grads[2 * i + 1])
            if i > 0:
                grad_x = self.grad_outs[i - 1]
                if onednn:
                    grad_x = self.grad_outs[i - 1] = _linear_onednn(g, self.weights_t[i], None)
                    self.grad_outs_t[i - 1] = grad_x.t()
                else:
                    torch.mm(g, self.weights[i], out=grad_x)
                # ReLU's backward reads its output (the layer below's out buffer), as autograd's
                # in-place relu_ does.
                g = _threshold_backward(grad_x, x, 0, grad_input=grad_x)
                g_t = self.grad_outs_t[i - 1]
        if self.param_grads:
            return None
        if self.onednn[0]:
            self.grad_input = _linear_onednn(g, self.weights_t[0], None)
            return self.grad_input
        return torch.mm(g, self.weights[0], out=self.grad_input)


class _AdamKernel:
    """`optimizer.step()` of a fused torch Adam as its two kernel calls, without its Python.

    `Adam.step` regathers its parameters, gradients and state into lists on every call and
    regroups them by device (about 0.3 ms per call here, as long as the kernel itself). The
    lists are gathered once here and again whenever the optimizer's state tensors are replaced
    (`load_state_dict`, i.e. a restored checkpoint). Before the first step, the state is made as
    Adam's first `step()` makes it (`_init_state`). Hyperparameters are read from the param group on
    every step, so RLlib's learning-rate schedules still apply.
    """

    def __init__(self, optimizer: torch.optim.Optimizer, grads: Sequence[torch.Tensor],
                 params: Optional[Sequence[torch.Tensor]] = None):
        (group,) = optimizer.param_groups
        if not (isinstance(optimizer, torch.optim.Adam) and group["fused"] and not group["amsgrad"]
                and not group["differentiable"] and not group.get("decoupled_weight_decay", False)):
            raise ValueError("_AdamKernel runs a fused, non-amsgrad torch Adam only")
        self.optimizer = optimizer
        # `params`: a subset of the group's, stepped on its own (Adam is elementwise, each
        # parameter has its own step count: the same arithmetic as one step over the group).
        self.params: List[torch.Tensor] = list(group["params"] if params is None else params)
        if not {id(p) for p in self.params} <= {id(p) for p in group["params"]}:
            raise ValueError("_AdamKernel: params must be parameters of the optimizer's group")
        self.grads = list(grads)
        self._state: Optional[Tuple[List[torch.Tensor], List[torch.Tensor], List[torch.Tensor]]] = None

    def step(self) -> None:
        # The gradients go to the kernel as they are; no parameter's .grad is set: the update's
        # gradient buffers are shared between networks (FusedTD3Update), so a .grad would show
        # another network's gradient once the next backward ran.
        state = self.optimizer.state.get(self.params[0])
        if not state:
            self._init_state()
            state = self.optimizer.state[self.params[0]]
        if self._state is None or self._state[0][0] is not state["exp_avg"]:
            states = [self.optimizer.state[p] for p in self.params]
            # The parameters' step counts become views of one tensor: one add counts them all
            # (Adam's own _foreach_add_ is a kernel call per parameter on the CPU).
            self._steps = torch.stack([s["step"] for s in states])
            for i, s in enumerate(states):
                s["step"] = self._steps[i]
            self._state = ([s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states],
                           [s["step"] for s in states])
        exp_avgs, exp_avg_sqs, steps = self._state
        group = self.optimizer.param_groups[0]  # load_state_dict replaces the group dicts
        beta1, beta2 = group["betas"]
        self._steps.add_(1.0)
        torch._fused_adam_(self.params, self.grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                           lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                           eps=group["eps"], maximize=group["maximize"], grad_scale=None, found_inf=None)

    def _init_state(self) -> None:
        """The state a fused Adam's first `step()` creates (`Adam._init_group`): a float32 step
        of 0 and zero moments per parameter. Made here, not by `step()`, because `Adam.step`
        imports torch._dynamo (`_use_grad_for_differentiable`), ~1.5 CPU s of a trial's start-up
        (salas_ray/td3/torch/lazy_dynamo.py)."""
        for p in self.params:
            self.optimizer.state[p].update(
                step=torch.zeros((), dtype=torch.float32, device=p.device),
                exp_avg=torch.zeros_like(p, memory_format=torch.preserve_format),
                exp_avg_sq=torch.zeros_like(p, memory_format=torch.preserve_format))


class FusedTD3Update:
    """The critic step and the delayed actor step of `TD3TorchLearner`, without autograd.

    Holds buffers for one batch size and the module's parameters as they are now: the
    parameters are updated in place (by the same fused Adam optimizers), never replaced, so one
    instance serves the learner for its lifetime.
    """

    def __init__(self, module: TD3TorchRLModule, batch: int, *, actor_opt: torch.optim.Optimizer,
                 critic_opt: torch.optim.Optimizer, gamma: float, tau: float, policy_noise: float,
                 noise_clip: float, generator: torch.Generator, kernels: str = "mkl",
                 share_buffers: bool = True):
        if not supports(module):
            raise ValueError("the fused TD3 update needs plain fp32 Linear/ReLU networks "
                             "(activation 'relu', no bf16_matmul); use the autograd update")
        self.batch = batch
        self.gamma, self.policy_noise, self.noise_clip = gamma, policy_noise, noise_clip
        self.generator = generator
        self.tau = tau
        self.obs_dim, self.act_dim = module.obs_dim, module.act_dim
        if kernels == "onednn" and not onednn_available():
            raise ValueError("matmul_kernels='onednn': this torch build has no oneDNN (torch.backends.mkldnn); "
                             "use matmul_kernels='mkl'")
        # One set of hidden buffers serves every network whose activations are dead before the
        # next one's are made (critic_step runs Q_1's forward and backward before Q_2's); only
        # the actor's objective, Q_1 on (s, mu(s)), needs its own while the actor's are live.
        # (share_buffers=False: one set per network, the same values; the benchmark's reference.)
        q1 = _MLP(module.critic.q1, batch, "params", kernels)
        share = q1 if share_buffers else None
        self.q = [q1, _MLP(module.critic.q2, batch, "params", kernels, share=share)]
        self.actor = _MLP(module.actor.net, batch, "params", kernels, share=share)
        self.target_actor = _MLP(module.target_actor.net, batch, None, kernels, share=share)
        self.target_q = [_MLP(module.target_critic.q1, batch, None, kernels, share=share),
                         _MLP(module.target_critic.q2, batch, None, kernels, share=share)]
        # The actor's objective: Q_1 on (s, mu(s)), differentiated w.r.t. its input only.
        self.q1_of_actor = _MLP(module.critic.q1, batch, "input", kernels)
        self.sa = torch.empty(batch, self.obs_dim + self.act_dim)
        self.next_sa = torch.empty(batch, self.obs_dim + self.act_dim)
        self.actions = torch.empty(batch, self.act_dim)
        self.actor_grad_out = torch.empty(batch, self.act_dim)
        self.actor_q_grad = torch.full((batch, 1), -1.0 / batch)
        # Adam reads each network's gradients from its MLP's buffers.
        self.actor_adam = _AdamKernel(actor_opt, self.actor.grads)
        # Each critic's Adam step right after its backward, while its gradients are in cache.
        self.critic_adams = [
            _AdamKernel(critic_opt, q.grads, params=q.params) for q in self.q]
        pairs = module.get_target_network_pairs()
        self.online = [p for net, _ in pairs for p in net.parameters()]
        self.target = [p for _, net in pairs for p in net.parameters()]

    def critic_step(self, obs, actions, rewards, next_obs, terminateds) -> Tuple[torch.Tensor, torch.Tensor]:
        """losses.critic_targets + losses.critic_loss + backward + critic Adam step."""
        with torch.no_grad():
            # Target policy smoothing (losses.smoothed_target_actions).
            # (In place where losses.py makes new tensors: the same values.)
            next_actions = self.target_actor.forward(next_obs).tanh_()
            noise = torch.randn(next_actions.shape, generator=self.generator, dtype=next_actions.dtype)
            noise.mul_(self.policy_noise).clamp_(-self.noise_clip, self.noise_clip)
            next_actions.add_(noise).clamp_(-1.0, 1.0)
            torch.cat([next_obs, next_actions], dim=-1, out=self.next_sa)
            next_q = torch.minimum(self.target_q[0].forward(self.next_sa),
                                   self.target_q[1].forward(self.next_sa)).squeeze(-1)
            # y = r + gamma * (1 - terminated) * next_q, the products in losses.py's order.
            y = torch.rsub(terminateds, 1.0).mul_(self.gamma).mul_(next_q).add_(rewards)
            torch.cat([obs, actions], dim=-1, out=self.sa)
            diffs = []
            for q, adam in zip(self.q, self.critic_adams):  # each Q's forward, backward, Adam step
                diff = q.forward(self.sa).squeeze(-1) - y
                # d/dq of mean_b (q - y)^2, as autograd's pow and mean backward compute it.
                q.backward(((diff * 2.0) * (1.0 / self.batch)).unsqueeze(-1))
                diffs.append(diff)
                adam.step()  # Q_2's forward reads none of Q_1's parameters
            loss = (torch.stack(diffs) ** 2).mean(dim=1).sum()
            q_mean = torch.stack([self.q[0].outs[-1].squeeze(-1), self.q[1].outs[-1].squeeze(-1)]).mean()
        return loss, q_mean

    def actor_step(self, obs) -> torch.Tensor:
        """losses.actor_loss + the actor's gradient + actor Adam step + Polyak averaging."""
        with torch.no_grad():
            torch.tanh(self.actor.forward(obs), out=self.actions)
            torch.cat([obs, self.actions], dim=-1, out=self.sa)
            q1 = self.q1_of_actor.forward(self.sa).squeeze(-1)
            loss = -q1.mean()
            grad_sa = self.q1_of_actor.backward(self.actor_q_grad)
            grad_actions = grad_sa[:, self.obs_dim:]
            _tanh_backward(grad_actions, self.actions, grad_input=self.actor_grad_out)
            self.actor.backward(self.actor_grad_out)
        self.actor_adam.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.target, self.online, self.tau)
        return loss
