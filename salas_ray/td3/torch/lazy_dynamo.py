"""Keep torch._dynamo out of a TD3 process that never compiles: ~2 of a trial's ~6 CPU s start-up.

Importing `torch._dynamo` (torch.compile's tracer, with sympy and torch.fx's symbolic shapes)
costs 1.5-2 CPU s. A trial that does not compile imports it anyway, from three places that
only defer it:

- `torch.optim.Optimizer`'s `add_param_group`, `zero_grad`, `state_dict` and `load_state_dict`
  are wrapped in `torch._disable_dynamo`, which imports dynamo at the first call to build
  `torch._dynamo.disable(fn)`. That wrapper only tells a dynamo trace not to trace into `fn`;
  with dynamo not imported nothing is being traced, so calling `fn` itself is the same call.
  `keep_dynamo_unloaded` fills the wrapper's cache with a function that does exactly that, and
  hands over to `torch._dynamo.disable(fn)` once dynamo is imported (by torch.compile, or
  anything else), so a compiled program sees torch's own wrapper.
- RLlib's `set_torch_seed` calls `torch.use_deterministic_algorithms(True)`, which sets
  `torch._inductor.config.deterministic` (importing inductor, and with it dynamo) beside the
  flag it sets for eager ops. Its replacement here sets the same eager flag and sets inductor's
  only where inductor is already imported; `inductor_deterministic_as_eager` sets it before a
  torch.compile (the TD3 learner's `torch_compile_update`).
- `Adam.step` imports dynamo on every call (`_use_grad_for_differentiable`): the fused update
  never calls it (td3/torch/fused_update.py makes Adam's state itself), the autograd one does.

None of this changes a number: the same ops run, in the same order, on the same flags
(tests/test_td3_fused_update.py and tests/test_lazy_dynamo.py). The patches are process-wide
and idempotent; TD3's algorithm, env runners and learners apply them before RLlib seeds torch.
"""

from __future__ import annotations

import sys
from typing import Callable

import torch

_DISABLE_CACHE = "__dynamo_disable"  # the attribute torch._disable_dynamo caches its wrapper in
OPTIMIZER_METHODS = ("add_param_group", "zero_grad", "state_dict", "load_state_dict")


def dynamo_loaded() -> bool:
    return "torch._dynamo" in sys.modules


def _until_dynamo(fn: Callable, recursive: bool = True) -> Callable:
    """`fn` itself while dynamo is not imported; from then on `torch._dynamo.disable(fn)`, cached
    where torch._disable_dynamo caches it."""

    def call(*args, **kwargs):
        if dynamo_loaded():
            import torch._dynamo

            disabled = torch._dynamo.disable(fn, recursive, wrapping=False)
            setattr(fn, _DISABLE_CACHE, disabled)
            return disabled(*args, **kwargs)
        return fn(*args, **kwargs)

    call._salas_until_dynamo = True
    return call


def set_torch_seed(seed=None) -> None:
    """RLlib's `ray.rllib.utils.torch_utils.set_torch_seed` on a CPU torch, without importing
    inductor: the same seed and the same flags."""
    if seed is None:
        return
    if torch.version.cuda is not None:  # a CUDA build: RLlib's own
        from ray.rllib.utils.torch_utils import set_torch_seed as rllib_set_torch_seed

        rllib_set_torch_seed(seed)
        return
    torch.manual_seed(seed)
    torch._C._set_deterministic_algorithms(True, warn_only=False)
    if "torch._inductor.config" in sys.modules:
        sys.modules["torch._inductor.config"].deterministic = True
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False


def inductor_deterministic_as_eager() -> None:
    """Before a torch.compile: inductor's deterministic mode as `use_deterministic_algorithms`
    would have set it with the flag eager ops see."""
    import torch._inductor.config as inductor_config

    inductor_config.deterministic = torch.are_deterministic_algorithms_enabled()


def keep_dynamo_unloaded() -> None:
    """Apply both patches to this process (idempotent)."""
    for name in OPTIMIZER_METHODS:
        fn = getattr(getattr(torch.optim.Optimizer, name), "__wrapped__", None)
        if fn is not None and getattr(fn, _DISABLE_CACHE, None) is None:
            setattr(fn, _DISABLE_CACHE, _until_dynamo(fn))
    import ray.rllib.utils.debug.deterministic as deterministic

    deterministic.set_torch_seed = set_torch_seed
