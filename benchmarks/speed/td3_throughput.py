"""TD3 training throughput: salas_ray's TD3 (RLlib new API stack) vs stable-baselines3 and SBX.

Same process, same machine, same settings (1 env, batch 256, [256, 256] actor and critics,
1 gradient step per env step after the warm-up, Gaussian exploration 0.1, 1 torch thread),
measured in alternating chunks (A B A B ..., benchmarks/harness.py) so machine noise hits both
alike. Prints env
steps/s per variant (median over chunks), the ratios to SB3 and SBX (of the medians, and
"paired": the median over rounds of the ratio to SBX's chunk of the same round), the CPU cores each variant
kept busy (process CPU time / wall time), plus the compute floors, alternating too (chunks of
`--floor-chunk` updates): a bare loop doing only the same TD3 updates (no env, no RLlib), fused,
through autograd and in bf16, and each peer's own train() alone. With "ours f=1" timed, also the
fused update with other work before each update (untimed): one env step of that variant's env
runner, a sleep as long, a busy wait as long, or a write through 2 MB (twice the L2), as the f=1
loop's updates each follow an env step; their paired ratios to the back-to-back floor say what the
interleaving costs the update, and which of idling, being away, or losing the caches does it. `--json PATH` writes
it all.

One core each: the process is pinned to `--cores` CPUs (default 1) before torch or JAX start,
so every thread they make inherits the mask. Without the pin JAX runs its computation on a
second thread beside the Python one (XLA's async dispatch: 1.6 cores busy here, whatever
XLA_FLAGS say), which would compare two cores with one. Ray's own processes (GCS, raylet,
agents: about 7% of a core together) start on the machine's other CPUs, where it has any
(`benchmarks.common.local_ray`); before 2026-12-25 (session 23) they shared the timed core.

Variants:
  sb3 f=1      SB3, train_freq=1, gradient_steps=1 (its default for TD3)
  sb3 f=16     SB3, train_freq=16, gradient_steps=16
  sbx f=1      SBX (sbx-rl, the JAX stable-baselines: the CPU speed peer), train_freq=1
  sbx f=16     SBX, train_freq=16, gradient_steps=16
  ours f=1     rollout_fragment_length=1: one env step, then one update (the reference's loop)
  ours f=16    16 env steps, then 16 updates in one learner call (RLlib's way to amortize)
  ... bf16     the same with bf16_matmul=True: hidden 256x256 matmuls in bf16 (AMX here)
  ... autograd the same with fused_update=False: the update through autograd (same weights)
  ... onednn   the same with matmul_kernels="onednn" (td3.kernels): oneDNN's fp32 matmuls
  bare loop f=1, bare loop f=16
               the same loop with nothing of RLlib (gym's env, our actor, replay buffer and fused
               update): the ceiling of a leaner sampling path, not an agent (not in the default list)

    pip install -e ".[bench]"                                   # stable-baselines3 and sbx-rl
    python -m benchmarks.speed.td3_throughput                   # Reacher-v5 and Ant-v5
    python -m benchmarks.speed.td3_throughput --envs Reacher-v5 --chunk 500 --repeats 3 --json out.json
    python -m benchmarks.speed.td3_throughput --generic-kernels  # resources.mkl_kernels=false (the old default)

On a CPU that is not Intel's, torch's MKL runs generic kernels unless the preload of
`resources.mkl_kernels` (on by default, as here; `--generic-kernels` runs without it) answers
its vendor check; run both to compare (the first line says which ran; SBX's JAX does not use
MKL, so it is the same in both).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Callable, Dict, List

import gymnasium as gym
import numpy as np
import torch

from benchmarks.common import add_json_option, local_ray, write_results
from benchmarks.harness import Timed, alternate

BATCH = 256
HIDDEN = [256, 256]
BUFFER = 200_000
INTERLEAVED_SLEEP_S = 0.0003  # about one env step of the f=1 loop's sampling
#: The memory written between updates by "bare fused, after a sweep": twice this machine's 1 MB L2
#: per core, so the update finds none of its own lines there.
INTERLEAVED_SWEEP_BYTES = 2 << 20


def make_sb3(env_id: str, train_freq: int, learning_starts: int, seed: int, jax: bool = False):
    """SB3's TD3, or (jax=True) SBX's: the same API, settings and noise."""
    from stable_baselines3.common.noise import NormalActionNoise

    if jax:
        from sbx import TD3 as PeerTD3
    else:
        from stable_baselines3 import TD3 as PeerTD3

    env = gym.make(env_id)
    act_dim = env.action_space.shape[0]
    model = PeerTD3(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        buffer_size=BUFFER,
        learning_starts=learning_starts,
        batch_size=BATCH,
        train_freq=train_freq,
        gradient_steps=train_freq,
        action_noise=NormalActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim)),
        policy_kwargs={"net_arch": HIDDEN},
        seed=seed,
        verbose=0,
        **({} if jax else {"device": "cpu"}),
    )

    def run(steps: int) -> int:
        model.learn(steps, reset_num_timesteps=False)
        return steps

    run.model = model  # for the peer's own update floor
    return run


def make_peer_update(model, gradient_steps: int = 1):
    """The peer's own train() alone, as its f=`gradient_steps` loop calls it (replay sampling +
    `gradient_steps` jitted/torch updates per call; no env): `run(n)` does about n updates."""

    def run(n: int) -> int:
        calls = max(1, n // gradient_steps)
        for _ in range(calls):
            model.train(gradient_steps=gradient_steps, batch_size=BATCH)
        return calls * gradient_steps

    return run


def make_ours(env_id: str, fragment: int, learning_starts: int, seed: int, bf16: bool, compile_: bool,
              fused: bool = True, kernels: str = "mkl"):
    from salas_ray.td3 import TD3Config

    config = (
        TD3Config()
        .environment(env_id)
        .training(
            actor_lr=3e-4,
            critic_lr=3e-4,
            train_batch_size_per_learner=BATCH,
            num_steps_sampled_before_learning_starts=learning_starts,
            replay_buffer_config={"capacity": BUFFER},
            bf16_matmul=bf16,
            torch_compile_update=compile_,
            fused_update=fused,
            matmul_kernels=kernels,
        )
        .rl_module(model_config={"actor_hiddens": HIDDEN, "critic_hiddens": HIDDEN})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1, rollout_fragment_length=fragment)
        .debugging(seed=seed)
    )
    algo = config.build_algo()

    def run(steps: int) -> int:
        algo.config._is_frozen = False
        algo.config.min_sample_timesteps_per_iteration = steps
        algo.config._is_frozen = True
        before = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"), default=0)
        algo.train()
        return int(algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime")) - before)

    run.algo = algo  # (the interleaved floors sample with its env runner)
    return run


def build_module(obs_dim: int, act_dim: int):
    """Our TD3 RLModule (actor, twin critics and their targets) for the benchmark's networks."""
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from salas_ray.td3.torch.td3_torch_rl_module import TD3TorchRLModule

    module = RLModuleSpec(
        module_class=TD3TorchRLModule,
        observation_space=gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        action_space=gym.spaces.Box(-1, 1, (act_dim,), np.float32),
        model_config={"actor_hiddens": HIDDEN, "critic_hiddens": HIDDEN},
    ).build()
    module.make_target_networks()
    return module


def adam_pair(module):
    """The actor's and the critics' fused Adam, at the benchmark's learning rate (the learner's own)."""
    return (torch.optim.Adam(module.actor.parameters(), lr=3e-4, fused=True),
            torch.optim.Adam(module.critic.parameters(), lr=3e-4, fused=True))


def fused_update(module, actor_opt, critic_opt, generator, **options):
    """The learner's fused update (td3/torch/fused_update.py) for `module`, TD3's settings."""
    from salas_ray.td3.torch.fused_update import FusedTD3Update

    return FusedTD3Update(module, BATCH, actor_opt=actor_opt, critic_opt=critic_opt, gamma=0.99, tau=0.005,
                          policy_noise=0.2, noise_clip=0.5, generator=generator, **options)


def make_bare_update(obs_dim: int, act_dim: int, bf16: bool, fused: bool = False, kernels: str = "mkl",
                     share_buffers: bool = True):
    """The same TD3 update (our module, losses and fused Adam) with no RLlib, through autograd or
    (fused=True) the learner's default fp32 update (td3/torch/fused_update.py): `run(n)` does n updates.
    share_buffers=False: the fused update with one set of buffers per network (its reference)."""
    from salas_ray.td3 import losses
    from salas_ray.td3.torch.td3_torch_rl_module import set_hidden_matmul_dtype

    module = build_module(obs_dim, act_dim)
    set_hidden_matmul_dtype(module, torch.bfloat16 if bf16 else None)
    actor_opt, critic_opt = adam_pair(module)
    online = list(module.actor.parameters()) + list(module.critic.parameters())
    target = list(module.target_actor.parameters()) + list(module.target_critic.parameters())
    actor_params = list(module.actor.parameters())
    g = torch.Generator().manual_seed(0)
    obs, next_obs = torch.randn(BATCH, obs_dim), torch.randn(BATCH, obs_dim)
    actions, rewards = torch.rand(BATCH, act_dim) * 2 - 1, torch.randn(BATCH)
    terminateds = torch.zeros(BATCH)
    if fused:
        step = fused_update(module, actor_opt, critic_opt, g, kernels=kernels, share_buffers=share_buffers)

    def update(i: int):
        if fused:
            step.critic_step(obs, actions, rewards, next_obs, terminateds)
            if i % 2 == 0:
                step.actor_step(obs)
            return
        y = losses.critic_targets(module, rewards, next_obs, terminateds, gamma=0.99,
                                  policy_noise=0.2, noise_clip=0.5, generator=g)
        loss, _ = losses.critic_loss(module, obs, actions, y)
        critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        critic_opt.step()
        if i % 2 == 0:
            a_loss = losses.actor_loss(module, obs)
            for p, grad in zip(actor_params, torch.autograd.grad(a_loss, actor_params)):
                p.grad = grad
            actor_opt.step()
            with torch.no_grad():
                torch._foreach_lerp_(target, online, 0.005)

    done = [0]  # updates so far: the policy delay counts across chunks

    def run(n: int) -> int:
        for _ in range(n):
            update(done[0])
            done[0] += 1
        return n

    return run


class BareSampler:
    """A TD3 env step with nothing of RLlib: gym's env as gym.make makes it, our actor's forward
    (`_act`, as our env runner calls it) with Gaussian noise 0.1 (uniform in [-1, 1] while
    `random`), and our replay buffer's add. Not an agent: no episodes, metrics, checkpoints or
    connectors."""

    def __init__(self, env_id: str, seed: int):
        from salas_ray.td3.replay_buffer import TransitionReplayBuffer

        self.env = gym.make(env_id)
        self.obs_dim, self.act_dim = self.env.observation_space.shape[0], self.env.action_space.shape[0]
        self.module = build_module(self.obs_dim, self.act_dim)
        self.replay = TransitionReplayBuffer(BUFFER, self.obs_dim, self.act_dim)
        self.rng = np.random.default_rng(seed)
        space = self.env.action_space
        self._low, self._half_range = space.low, (space.high - space.low) / 2
        self._obs = self.env.reset(seed=seed)[0].astype(np.float32)
        self.steps = 0

    def step(self, random: bool = False) -> None:
        from ray.rllib.core.columns import Columns

        obs, act_dim = self._obs, self.act_dim
        if random:
            action = self.rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
        else:
            with torch.no_grad():
                action = self.module._act(torch.from_numpy(obs)[None])[0].numpy()
            action = np.clip(action + self.rng.normal(0.0, 0.1, act_dim), -1.0, 1.0).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = self.env.step(self._low + (action + 1.0) * self._half_range)
        next_obs = next_obs.astype(np.float32)
        self.replay.add({Columns.OBS: obs[None], Columns.ACTIONS: action[None], Columns.REWARDS: [reward],
                         Columns.NEXT_OBS: next_obs[None], Columns.TERMINATEDS: [float(terminated)]})
        self._obs = self.env.reset()[0].astype(np.float32) if terminated or truncated else next_obs
        self.steps += 1


def make_bare_loop(env_id: str, fragment: int, learning_starts: int, seed: int):
    """The same TD3 loop with nothing of RLlib: a `BareSampler` and our fused update; `fragment`
    env steps, then as many updates. Not the agent (no episodes, metrics, checkpoints or
    connectors): the rate our loop would reach if RLlib's sampling path and learner call cost
    nothing, the ceiling a leaner sampling path could reach. `run(n)` does n env steps. (Before
    2026-12-25, session 23, its actor ran through nn.Module's call instead of `_act`.)"""
    from ray.rllib.core.columns import Columns

    sampler = BareSampler(env_id, seed)
    step = fused_update(sampler.module, *adam_pair(sampler.module), torch.Generator().manual_seed(seed))
    updates = [0]

    def update(columns):
        tensors = [torch.from_numpy(columns[key]) for key in
                   (Columns.OBS, Columns.ACTIONS, Columns.REWARDS, Columns.NEXT_OBS, Columns.TERMINATEDS)]
        for i in range(fragment):
            batch = [t[i * BATCH:(i + 1) * BATCH] for t in tensors]
            step.critic_step(*batch)
            updates[0] += 1
            if updates[0] % 2 == 0:
                step.actor_step(batch[0])

    def run(n: int) -> int:
        for _ in range(n):
            sampler.step(random=sampler.steps < learning_starts)
            if sampler.steps >= learning_starts and sampler.steps % fragment == 0:
                update(sampler.replay.sample(fragment * BATCH, sampler.rng))
        return n

    return run


def busy_wait(seconds: float) -> None:
    """Spin for `seconds` on the clock: the core stays busy and touches almost no memory."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def make_interleaved_update(update, between: Callable[[], None]):
    """The bare update (`update(1)`: one update) with `between()` run untimed before each one: how
    fast an update runs right after other work, as each update of the f=1 loop does after its env
    step. Times only the updates (Timed)."""
    def run(n: int):
        total = 0.0
        for _ in range(n):
            between()
            start = time.perf_counter()
            update(1)
            total += time.perf_counter() - start
        return Timed(n, total)

    return run


def gemm_rates(n: int = 256, rounds: int = 7, calls: int = 500) -> Dict[str, float]:
    """GFLOP/s of one n x n x n fp32 matmul (the hidden layers' shape) per library, one thread each,
    in alternating chunks of `calls` calls: torch (its BLAS: MKL in the x86 wheels), torch's oneDNN
    (td3.kernels: onednn), numpy (its BLAS:
    OpenBLAS in the PyPI wheels), JAX (XLA). numpy's BLAS is held to one thread (threadpoolctl):
    unlimited it takes every core it may."""
    from threadpoolctl import threadpool_limits

    limits = threadpool_limits(1, user_api="blas")
    a, b = torch.randn(n, n), torch.randn(n, n)
    an, bn = a.numpy(), b.numpy()
    calls_by_name = {"torch": lambda: torch.mm(a, b), "numpy": lambda: an @ bn}
    from salas_ray.td3.torch.fused_update import _linear_onednn, onednn_available

    if onednn_available():  # what td3.kernels: onednn runs (a @ b as a @ (b.T).T)
        b_t = b.t()
        calls_by_name["torch onednn"] = lambda: _linear_onednn(a, b_t, None)
    try:
        import jax
        import jax.numpy as jnp

        ja, jb = jnp.asarray(an), jnp.asarray(bn)
        jmm = jax.jit(lambda x, y: x @ y)
        calls_by_name["jax"] = lambda: jmm(ja, jb).block_until_ready()
    except ImportError:
        pass

    def repeat(call):
        def run(k: int) -> int:
            for _ in range(k):
                call()
            return k

        return run

    timings = alternate({name: repeat(call) for name, call in calls_by_name.items()}, chunk=calls, rounds=rounds,
                        warmup=20)
    limits.restore_original_limits()
    return {name: 2 * n**3 * rate / 1e9 for name, rate in timings.medians().items()}


def pin(parser: argparse.ArgumentParser, cores: int) -> List[int]:
    """Pin this process to its first `cores` allowed CPUs (0: leave it), before torch, JAX or Ray
    start threads (they inherit the mask); returns the CPUs pinned to ([]: none)."""
    if not cores:
        return []
    allowed = sorted(os.sched_getaffinity(0))
    if cores > len(allowed):
        parser.error(f"--cores {cores}: this process may use only {len(allowed)} CPUs")
    os.sched_setaffinity(0, allowed[:cores])
    return allowed[:cores]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["Reacher-v5", "Ant-v5"])
    parser.add_argument("--chunk", type=int, default=1000, help="env steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=5, help="timed chunks per variant (and per update floor)")
    parser.add_argument("--floor-chunk", type=int, default=256, help="updates per timed chunk of the update floors")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--variants", nargs="+",
                        default=["sb3 f=1", "sbx f=1", "ours f=1", "ours f=1 onednn", "ours f=1 bf16", "sb3 f=16",
                                 "sbx f=16", "ours f=16", "ours f=16 onednn", "ours f=16 bf16"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cores", type=int, default=1,
                        help="pin the process to this many CPUs (0: no pinning, all the machine's cores)")
    kernels = parser.add_mutually_exclusive_group()
    kernels.add_argument("--mkl-kernels", dest="mkl_kernels", action="store_true", default=True,
                         help="run with resources.mkl_kernels' preload, as the default config does (MKL's kernels "
                              "for the CPU on any vendor; the process starts again with it, as MKL reads it at start)")
    kernels.add_argument("--generic-kernels", dest="mkl_kernels", action="store_false",
                         help="run without it: resources.mkl_kernels=false, MKL's generic kernels on a CPU that is "
                              "not Intel's")
    add_json_option(parser)
    args = parser.parse_args(argv)
    from salas_ray import mkl_kernels

    if args.mkl_kernels:
        mkl_kernels.restart_with_preload()
    elif mkl_kernels.active():
        sys.exit("--generic-kernels: this process runs with the preload (LD_PRELOAD); start it without")
    print(f"MKL preload (resources.mkl_kernels): {'on' if mkl_kernels.active() else 'off'}; "
          f"CPU vendor {mkl_kernels.cpu_vendor()}; MKL picks generic kernels without it: {mkl_kernels.needed()}")
    pinned = pin(parser, args.cores)
    # JAX on one core too (set before sbx imports jax).
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

    torch.set_num_threads(1)
    import ray

    local_ray(away_from_cpus=pinned)  # Ray's own processes off the timed core
    import salas_ray.envs  # noqa: F401  (registers envs; harmless here)

    results: Dict[str, Dict] = {}
    for env_id in args.envs:
        env = gym.make(env_id)
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        env.close()
        runners: Dict[str, Callable[[int], int]] = {}
        for name in args.variants:
            fragment = int(name.split("f=")[1].split()[0])
            if name.startswith("bare loop"):
                runners[name] = make_bare_loop(env_id, fragment, args.learning_starts, args.seed)
            elif name.startswith(("sb3", "sbx")):
                runners[name] = make_sb3(env_id, fragment, args.learning_starts, args.seed, jax=name.startswith("sbx"))
            else:
                runners[name] = make_ours(env_id, fragment, args.learning_starts, args.seed,
                                          bf16="bf16" in name, compile_="compile" in name,
                                          fused="autograd" not in name,
                                          kernels="onednn" if "onednn" in name else "mkl")
            runners[name](args.learning_starts + 2 * fragment)  # warm-up: past learning_starts
        timings = alternate(runners, chunk=args.chunk, rounds=args.repeats)  # A B A B ...
        floors = {"bare fused floor": make_bare_update(obs_dim, act_dim, bf16=False, fused=True),
                  "bare fused, own buffers": make_bare_update(obs_dim, act_dim, bf16=False, fused=True,
                                                              share_buffers=False),
                  "bare onednn floor": make_bare_update(obs_dim, act_dim, bf16=False, fused=True, kernels="onednn"),
                  "bare torch floor": make_bare_update(obs_dim, act_dim, bf16=False),
                  "bare floor bf16": make_bare_update(obs_dim, act_dim, bf16=True)}
        if "ours f=1" in runners:
            # The same bare update, each after one env step of the f=1 loop's env runner (its
            # sample(), untimed), or after a sleep as long as one: the f=1 loop's updates run after
            # other work, the bare floor's back to back.
            sampler = runners["ours f=1"].algo.env_runner_group.local_env_runner
            bare = make_bare_update(obs_dim, act_dim, bf16=False, fused=True)
            floors["bare fused, after a sample"] = make_interleaved_update(
                bare, lambda: sampler.sample(num_timesteps=1, explore=True))
            floors["bare fused, after a sleep"] = make_interleaved_update(bare, lambda: time.sleep(INTERLEAVED_SLEEP_S))
            # Which part of "other work" slows it: the core idling (a sleep) or only being away
            # (a busy wait as long, which touches almost no memory), or the caches being
            # overwritten (a sweep through INTERLEAVED_SWEEP_BYTES, no idling).
            floors["bare fused, after a busy wait"] = make_interleaved_update(bare, lambda: busy_wait(INTERLEAVED_SLEEP_S))
            sweep = np.zeros(INTERLEAVED_SWEEP_BYTES // 8)
            floors["bare fused, after a sweep"] = make_interleaved_update(bare, lambda: np.add(sweep, 1.0, out=sweep))
        floors.update({f"{peer} train({f}) only": make_peer_update(runners[f"{peer} f={f}"].model, gradient_steps=f)
                       for peer in ("sbx", "sb3") for f in (1, 16) if f"{peer} f={f}" in runners})
        floor_timings = alternate(floors, chunk=args.floor_chunk, rounds=args.repeats, warmup=32)
        print(f"\n{env_id} (obs {obs_dim}, act {act_dim}), batch {BATCH}, {HIDDEN}, 1 update/env step, "
              f"1 torch thread, {args.repeats} x {args.chunk} steps per variant, "
              f"{'pinned to ' + str(args.cores) + ' CPU(s)' if args.cores else 'not pinned'}")
        print(f"{'variant':<18}{'env steps/s (median)':>22}{'min':>8}{'max':>8}{'vs sb3 f=1':>12}{'vs sb3 same f':>15}"
              f"{'vs sbx same f':>15}{'paired':>9}{'cores busy':>12}")
        summary = timings.summary()
        for name, r in timings.rates.items():
            fragment = name.split("f=")[1].split()[0]
            sb3, sbx = f"sb3 f={fragment}", f"sbx f={fragment}"
            row = summary["variants"][name]
            # paired: round by round (the two ran a few seconds apart), the median of the ratios to SBX.
            row.update({"vs_sb3_f1": timings.ratio(name, "sb3 f=1"), "vs_sb3_same_f": timings.ratio(name, sb3),
                        "vs_sbx_same_f": timings.ratio(name, sbx), "paired_vs_sbx": timings.paired(name, sbx)})
            print(f"{name:<18}{row['median']:>22.1f}{min(r):>8.1f}{max(r):>8.1f}{row['vs_sb3_f1']:>12.2f}"
                  f"{row['vs_sb3_same_f']:>15.2f}{row['vs_sbx_same_f']:>15.2f}{row['paired_vs_sbx']:>9.2f}"
                  f"{timings.cores_busy(name):>12.2f}")
        what = {"bare fused floor": "fp32, the learner's fused update, no env, no RLlib",
                "bare fused, own buffers": "the same, one set of buffers per network",
                "bare onednn floor": "the same with td3.kernels: onednn",
                "bare torch floor": "fp32 through autograd, no env, no RLlib",
                "bare floor bf16": "bf16 hidden matmuls",
                "bare fused, after a sample": "the fused update, each after one env step of ours f=1 (untimed)",
                "bare fused, after a sleep": f"the fused update, each after a {INTERLEAVED_SLEEP_S * 1e3:.1f} ms sleep",
                "bare fused, after a busy wait": f"the fused update, each after a {INTERLEAVED_SLEEP_S * 1e3:.1f} ms busy wait",
                "bare fused, after a sweep": f"the fused update, each after writing {INTERLEAVED_SWEEP_BYTES >> 20} MB"}
        for name in floors:
            print(f"{name:<28}{floor_timings.median(name):>12.1f}  updates/s "
                  f"({what.get(name, 'its replay sample + update, no env')})")
        shared = floor_timings.paired("bare fused floor", "bare fused, own buffers")
        print(f"fused update, shared buffers / one set per network, paired: {shared:.3f}")
        interleaved = {name: floor_timings.paired(name, "bare fused floor") for name in floors
                       if name.startswith("bare fused, after")}
        for name, ratio in interleaved.items():
            print(f"{name} / back to back, paired: {ratio:.3f}")
        gemm = gemm_rates()
        print("fp32 256x256x256 matmul, GFLOP/s: " + ", ".join(f"{k} {v:.0f}" for k, v in gemm.items()))
        results[env_id] = {"obs_dim": obs_dim, "act_dim": act_dim, "env_steps_per_s": summary,
                           "updates_per_s": floor_timings.summary(), "shared_buffers_paired": shared,
                           "interleaved_paired": interleaved,
                           "matmul_gflops": gemm}
    ray.shutdown()
    write_results(args.json, {"batch": BATCH, "hidden": HIDDEN, "cores": args.cores, "chunk": args.chunk,
                              "interleaved_sleep_s": INTERLEAVED_SLEEP_S,
                              "interleaved_sweep_bytes": INTERLEAVED_SWEEP_BYTES,
                              "repeats": args.repeats, "envs": results})


if __name__ == "__main__":
    main()
