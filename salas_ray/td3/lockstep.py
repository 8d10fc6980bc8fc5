"""Deterministic episodes stepped in lockstep: one batched actor forward per step for all of them.

The paper's protocol evaluates 100 deterministic episodes every 10k env steps; for Swimmer20 and
Ant that is ten times the training steps. Stepped one episode at a time, every env step pays a
one-row actor forward and a pass through the connectors, several times the MuJoCo step itself.
Here up to `width` envs step together: each step stacks the observations of the episodes still
running, calls `act` once on that batch, and steps each env with its row. An episode that ends
(terminated or truncated: the env's own horizon) leaves the batch at once, and its slot takes
the next episode not yet started, so the episodes are the same whatever the width.

What an episode is, and in which order the episodes come, is the caller's `start(j, env)`: it
puts episode j into a slot's env (a seeded reset, or a snapshot of a reset) and returns its first
observation and info. Results come back in episode order.

Exactness: a batched matmul may round a row's dot products differently from the one-row forward
(BLAS picks other kernels for other shapes), so actions can differ from the sequential path's in
the last float32 bit, and returns by what the dynamics make of that.
`benchmarks/speed/rollout_speed.py` measures it; `TD3Config.evaluation_lockstep` is the switch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

#: Episodes stepped together at most (more wait for a free slot): past a hundred or so the
#: batched forward gains little, while each slot holds a whole env.
LOCKSTEP_WIDTH = 128

#: start(j, env) -> (first observation, reset info) of episode j, put into `env`.
Start = Callable[[int, Any], Tuple[Any, Dict[str, Any]]]
#: act(observations (n, obs dim) float32) -> (module actions (n, d), env actions (n, k)).
Act = Callable[[np.ndarray], Tuple[np.ndarray, np.ndarray]]


@dataclass
class LockstepEpisodes:
    """One entry per episode, in episode order (per-step lists only when kept)."""

    returns: List[float]
    lengths: List[int]
    infos: List[Dict[str, Any]]  # each episode's reset info
    terminated: List[bool]
    observations: Optional[List[List[np.ndarray]]] = None  # L + 1 each: the reset's, then each step's
    module_actions: Optional[List[List[np.ndarray]]] = None  # L each
    env_actions: Optional[List[List[np.ndarray]]] = None
    rewards: Optional[List[List[float]]] = None
    ended: List[Any] = field(default_factory=list)  # what `on_end(j, env)` returned, per episode


def run_lockstep(envs: List[Any], start: Start, act: Act, num_episodes: int, *, keep: bool = False,
                 on_end: Optional[Callable[[int, Any], Any]] = None) -> LockstepEpisodes:
    """Run episodes 0..num_episodes-1 over the slot `envs`, all running episodes stepped together.

    `on_end(j, env)`, if given, is called as episode j ends, with the env it ran in (before the
    slot takes another episode); its return values are kept in `ended`.
    """
    n = int(num_episodes)
    if n < 0:
        raise ValueError(f"num_episodes must be >= 0, got {num_episodes}")
    if n and not envs:
        raise ValueError("run_lockstep needs at least one env")
    returns, lengths, infos, terminated = [0.0] * n, [0] * n, [None] * n, [False] * n
    per_step = {name: [None] * n for name in ("observations", "module_actions", "env_actions", "rewards")} if keep else {}
    ended: List[Any] = [None] * n
    episode_of: Dict[int, int] = {}  # slot -> its running episode
    latest: Dict[int, np.ndarray] = {}  # slot -> the observation its next action answers
    next_episode = 0

    def begin(slot: int) -> None:
        nonlocal next_episode
        j = next_episode
        next_episode += 1
        obs, info = start(j, envs[slot])
        infos[j] = dict(info)
        episode_of[slot], latest[slot] = j, obs
        if keep:
            per_step["observations"][j] = [np.asarray(obs, np.float32).ravel()]
            for name in ("module_actions", "env_actions", "rewards"):
                per_step[name][j] = []

    for slot in range(min(len(envs), n)):
        begin(slot)
    while episode_of:
        slots = sorted(episode_of)
        batch = np.stack([np.asarray(latest[s], np.float32).ravel() for s in slots])
        module_actions, env_actions = act(batch)
        for row, slot in enumerate(slots):
            j = episode_of[slot]
            obs, reward, term, trunc, _ = envs[slot].step(env_actions[row])
            returns[j] += float(reward)  # left to right, as RLlib's episode return sums
            lengths[j] += 1
            if keep:
                per_step["observations"][j].append(np.asarray(obs, np.float32).ravel())
                per_step["module_actions"][j].append(np.asarray(module_actions[row], np.float32))
                per_step["env_actions"][j].append(np.asarray(env_actions[row], np.float32))
                per_step["rewards"][j].append(float(reward))
            if term or trunc:
                terminated[j] = bool(term)
                if on_end is not None:
                    ended[j] = on_end(j, envs[slot])
                del episode_of[slot], latest[slot]
                if next_episode < n:
                    begin(slot)
            else:
                latest[slot] = obs
    return LockstepEpisodes(returns, lengths, infos, terminated, ended=ended,
                            **{name: per_step.get(name) for name in ("observations", "module_actions",
                                                                     "env_actions", "rewards")})


class NotExact(Exception):
    """An exact lockstep batch whose actions a one-row forward rounds otherwise."""


def checked_first_batch(act: Act, one_row: Act) -> Act:
    """`act`, its first batch checked against `one_row` on each row alone (the env actions, bit
    for bit); NotExact if any differs. What makes an "exact" lockstep trustworthy on a machine
    whose kernels were never probed: one batch per round costs one sequential step."""
    checked = []

    def checked_act(obs: np.ndarray):
        actions = act(obs)
        if not checked:
            checked.append(True)
            rows = np.concatenate([np.asarray(one_row(obs[i:i + 1])[1]) for i in range(len(obs))])
            if not np.array_equal(rows, np.asarray(actions[1])):
                raise NotExact("batched actions differ from one-row ones in the last bits on this machine")
        return actions

    return checked_act


def module_actions(module: Any, to_env: Any, *, row_by_row: bool) -> Act:
    """An `Act` of an RLModule's deterministic actions through its module-to-env pipeline
    `to_env` (row_by_row: each row rounded as a one-row forward rounds it, the module's
    `act_row_by_row`; else its batched `forward_inference`)."""
    import torch
    from ray.rllib.core.columns import Columns

    def act(obs: np.ndarray):
        batch = torch.from_numpy(obs)
        out = ({Columns.ACTIONS: module.act_row_by_row(batch)} if row_by_row
               else module.forward_inference({Columns.OBS: batch}))
        out = to_env(rl_module=module, batch=out, episodes=[None] * len(obs), explore=False, shared_data={})
        return np.asarray(out[Columns.ACTIONS]), np.asarray(out[Columns.ACTIONS_FOR_ENV])

    return act


def lockstep_actions(module: Any, to_env: Any, mode: str) -> Act:
    """The `Act` of lockstep `mode`: "exact", row by row with its first batch checked against
    one-row forwards (`checked_first_batch`); "batched", plain batched forwards."""
    batched = module_actions(module, to_env, row_by_row=False)
    if mode == "exact":
        return checked_first_batch(module_actions(module, to_env, row_by_row=True), batched)
    return batched


def rng_states(env: Any) -> List[Any]:
    """The state of every numpy Generator an env and its wrappers hold (what draws the next
    episode), outermost first: two envs with equal lists draw the same next reset."""
    import gymnasium as gym

    states = []
    while True:
        states += [value.bit_generator.state for value in vars(env).values() if isinstance(value, np.random.Generator)]
        if not isinstance(env, gym.Wrapper):
            return states
        env = env.env


def wrapper_chain(env: Any) -> List[Tuple[type, Optional[int]]]:
    """The types of an env's wrappers, outermost first, down to the env (with each TimeLimit's
    horizon)."""
    import gymnasium as gym

    chain = []
    while True:
        chain.append((type(env), getattr(env, "_max_episode_steps", None)))
        if not isinstance(env, gym.Wrapper):
            return chain
        env = env.env


def twin_env(env: Any) -> Optional[Any]:
    """A new env made as `env` was (gym.make of its spec), with the same wrappers; None where
    no such make gives the same wrapper chain. (A deep copy would not do: envs keep numpy views
    into their MjData, which a copy turns into arrays of their own.)"""
    import gymnasium as gym

    spec = getattr(env, "spec", None)
    if spec is None:
        return None
    chain = wrapper_chain(env)
    # The spec of a wrapped env names the horizon of a TimeLimit its entry point may have added
    # itself: making it again then adds a second one, unless told not to.
    for extra in ({}, {"max_episode_steps": -1}):
        try:
            twin = gym.make(spec, **extra)
        except Exception:  # noqa: BLE001 (an env that cannot be made again from its spec)
            continue
        if wrapper_chain(twin) == chain:
            return twin
        twin.close()
    return None

