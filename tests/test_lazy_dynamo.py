"""td3/torch/lazy_dynamo.py: a TD3 process that does not compile never imports torch._dynamo, and
runs with the flags and numbers it would have had with it.

Each check runs in a fresh Python (this test process may have imported dynamo long ago).
"""

import json
import os
import subprocess
import sys
import textwrap

from tests.helpers import ROOT


def _python(code: str) -> dict:
    """Run `code` in a fresh interpreter at the repository root; what it prints last, as JSON."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


_FLAGS = """
        import sys
        def flags():
            import torch
            inductor = sys.modules.get("torch._inductor.config")
            return {"deterministic": torch.are_deterministic_algorithms_enabled(),
                    "warn_only": torch.is_deterministic_algorithms_warn_only_enabled(),
                    "cudnn": [torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark],
                    "seed": torch.initial_seed(), "draw": torch.rand(3).tolist(),
                    "inductor": None if inductor is None else inductor.deterministic}
"""


def test_a_td3_learner_and_env_runner_train_save_and_restore_without_importing_dynamo():
    got = _python("""
        import sys
        import gymnasium as gym, numpy as np
        from ray.rllib.core import DEFAULT_MODULE_ID
        from salas_ray.td3 import TD3Config
        from salas_ray.td3.env_runner import TD3EnvRunner
        from tests.replay_batches import replay_batch
        config = (TD3Config().environment("Pendulum-v1")
                  .training(train_batch_size_per_learner=16, num_steps_sampled_before_learning_starts=0,
                            replay_buffer_config={"capacity": 1000})
                  .rl_module(model_config={"actor_hiddens": [32, 32], "critic_hiddens": [32, 32]})
                  .debugging(seed=3))
        space = gym.make("Pendulum-v1")
        group = config.build_learner_group(spaces={DEFAULT_MODULE_ID: (space.observation_space, space.action_space)})
        runner = TD3EnvRunner(config=config)
        runner.sample(num_timesteps=20, random_actions=True)
        for seed in range(3):
            group.update(batch=replay_batch(2, 16, 3, 1, seed))
        state = group.get_state()  # the optimizers' state_dict()
        group.set_state(state)  # their load_state_dict()
        group.update(batch=replay_batch(2, 16, 3, 1, 9))
        runner.set_state(runner.get_state())
        kernels = group._learner.update_kernels()
        import json, torch
        print(json.dumps({"dynamo": "torch._dynamo" in sys.modules, "inductor": "torch._inductor" in sys.modules,
                          "kernels": kernels, "deterministic": torch.are_deterministic_algorithms_enabled()}))
    """)
    assert got == {"dynamo": False, "inductor": False, "kernels": "fused mkl", "deterministic": True}


def test_the_seed_sets_the_flags_and_draws_that_rllibs_set_torch_seed_does():
    both = _python(_FLAGS + """
        import torch
        from ray.rllib.utils.torch_utils import set_torch_seed
        set_torch_seed(11)  # RLlib's: imports inductor to set its deterministic mode
        rllib = flags()
        torch.use_deterministic_algorithms(False)
        sys.modules["torch._inductor.config"].deterministic = False
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = False, True
        from salas_ray.td3.torch import lazy_dynamo
        lazy_dynamo.set_torch_seed(11)  # inductor already imported: set at once
        import json; print(json.dumps({"rllib": rllib, "ours": flags()}))
    """)
    rllib = both["rllib"]
    assert rllib["deterministic"] and rllib["inductor"] is True
    assert both["ours"] == rllib
    ours = _python(_FLAGS + """
        from salas_ray.td3.torch import lazy_dynamo
        lazy_dynamo.set_torch_seed(11)
        before = flags()
        lazy_dynamo.inductor_deterministic_as_eager()  # what a torch.compile'd update runs first
        import json; print(json.dumps({"before": before, "after": flags()["inductor"]}))
    """)
    assert ours["before"] == {**rllib, "inductor": None}  # the same, inductor not imported ...
    assert ours["after"] is True  # ... and set as RLlib's sets it once something compiles


def test_optimizer_methods_hand_over_to_torchs_dynamo_disable_once_dynamo_is_imported():
    got = _python("""
        import sys, json, torch
        from salas_ray.td3.torch import lazy_dynamo
        lazy_dynamo.keep_dynamo_unloaded()
        lazy_dynamo.keep_dynamo_unloaded()  # idempotent
        p = torch.nn.Parameter(torch.ones(3))
        opt = torch.optim.Adam([p], lr=0.1, fused=True)
        opt.zero_grad()
        opt.load_state_dict(opt.state_dict())
        before = "torch._dynamo" in sys.modules
        cache = lambda: getattr(torch.optim.Optimizer.zero_grad.__wrapped__, "__dynamo_disable")
        lazy = getattr(cache(), "_salas_until_dynamo", False)
        import torch._dynamo
        opt.zero_grad()
        after = getattr(cache(), "_salas_until_dynamo", False)
        # a compiled function that calls it still compiles and runs (torch's own disable)
        step = torch.compile(lambda x: (opt.zero_grad(), x * 2)[1], backend="eager")
        out = step(torch.ones(2)).tolist()
        print(json.dumps({"before": before, "lazy": lazy, "after": after, "out": out}))
    """)
    assert got == {"before": False, "lazy": True, "after": False, "out": [2.0, 2.0]}
