"""What an experiment will cost, before anything runs: env steps per stage and core-hours.

Training stages are counted in TD3 env steps (each one also pays a gradient update), evaluation
and rollouts in episode steps (no update: far cheaper, listed apart). Two figures per stage:
the upper bound (no run of the config can spend more there) and the expected figure with early
stop, for which the search's decisions are assumed to come at `decide_at` x the latent budget
(the search log of a finished run gives the true figure: search.json's cost). Early stop moves
steps from the search to the target stage: the k~* search agents it stopped are continued there
to their full budget before fine-tuning, so the target's upper bound holds that continuation at
its largest (a decision at the first evaluation), while the total's counts the search and the
continuation once: together they never exceed the search run without early stop.
Core-hours divide the training steps by a TD3 throughput (env steps/s of one trial on one core)
and the rollout steps by a rollout throughput, both measured here with a short run of the
config's own TD3 unless given, and add each trial's start-up: the CPU seconds a fresh trial
process spends before its first step (Ray's worker, importing torch, MuJoCo and RLlib, building
the algorithm), times the trials each stage starts. It is measured the same way, in a fresh Ray
worker (`trial_startup_cpu_s`); for a short stage it is much of the cost.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from salas_ray import mkl_kernels
from salas_ray.pipeline import stage_table
from salas_ray.pipeline.config import ExperimentConfig


#: Timed training iterations of a throughput measurement (their median is the rate).
TRAIN_CHUNKS = 3
#: With early stop, where the search's decisions are expected, as a fraction of the latent budget.
#: A dim is decided when its median curve reaches beta, or passes t_native without (SPEC section 1),
#: so where depends on the run. The eight searches published in docs/results (RT4 and RT8,
#: 2026-12: 19 decisions) decided at 0.15-0.4 of it (median 0.2), and their trials ran on past
#: the decision by 0-33% (median 20%, the stopper acting on the next result): 0.25 in all. It was 0.5.
DECIDE_AT = 0.25


@dataclass
class StageCost:
    stage: str
    train_upper: int  # TD3 env steps without early stop: every trial to its budget
    train_expected: int  # with early stop: the search decides early, its k~* agents are continued
    rollout_steps: int  # evaluation episodes, datasets, random baseline, sweeps (no updates)
    what: str
    batches: int = 0  # expected sets of trials started anew (each pays Tune's trial start-up): progress.py's ETA
    trial_starts: int = 0  # trial processes it starts, each paying the start-up CPU (`trial_startup_cpu_s`)


def _horizon(exp: ExperimentConfig) -> int:
    from salas_ray.envs.physics_table import make_env

    env = make_env(exp.env, dict(exp.env_config))
    try:
        return int(getattr(env.spec, "max_episode_steps", None) or 1000)
    finally:
        env.close()


def search_dims(dims) -> int:
    """The most dims Algorithm 1 can evaluate over K (the depth of its decision tree)."""
    from salas_ray.search.decision import INF, BinarySearchState

    def depth(state: BinarySearchState) -> int:
        dim = state.next_dim()
        if dim is None:
            return 0
        return 1 + max(depth(state.record(dim, t)) for t in (0.0, INF))  # beats native, or not

    return depth(BinarySearchState(tuple(dims), 1.0))


def continuation(exp: ExperimentConfig, decided: int) -> Tuple[int, int]:
    """(expected, upper) env steps of continuing the k~* search agents that early stop ended to
    the full latent budget (fine-tuning starts from fully trained sources): expected from a
    decision at `decided` steps, upper from one at the first evaluation, the earliest there is."""
    s, b = exp.seeds, exp.budgets
    if not (exp.target.finetune and exp.search.early_stop):
        return 0, 0
    first = min(exp.evaluation.every, b.latent_source)
    return s.source * (b.latent_source - decided), s.source * (b.latent_source - first)


def stage_costs(exp: ExperimentConfig, decide_at: float = DECIDE_AT) -> List[StageCost]:
    horizon, ev = _horizon(exp), exp.evaluation
    evals = lambda budget: (budget // ev.every) * ev.episodes * horizon  # noqa: E731
    s, b = exp.seeds, exp.budgets
    dims = (len(exp.latent.dims) if exp.search.mode == "exhaustive" else search_dims(exp.latent.dims)
            ) * (3 if exp.search.speculative and exp.search.mode == "binary" else 1)
    # Early stop decides at the first evaluation at the soonest.
    # A criterion that keeps a winning dim to the budget (search.criteria) is planned at the budget.
    from salas_ray.search.criteria import criterion

    early = exp.search.early_stop and criterion(exp.search.criterion).stops_winners_early
    decided = max(int(b.latent_source * decide_at), min(ev.every, b.latent_source)) if early else b.latent_source
    # k~* and the extra dims (every dim of K under hindsight, one of them k~*).
    latent_agents = (len(set(exp.latent.dims) | set(exp.target.extra_latent_dims)) if exp.target.hindsight
                     else 1 + len(exp.target.extra_latent_dims))
    target_agents = 1 + (1 if exp.target.native_plus_mu else 0) + latent_agents
    finetuned = 2 * s.source * s.finetune_per_agent if exp.target.finetune else 0
    continued, continued_upper = continuation(exp, decided)
    swept = (1 + latent_agents) * s.target
    # One Tune experiment per target agent and fine-tuned agent, and one for the continuation;
    # the search starts each dim's seeds as one batch.
    target_batches = target_agents + (2 if exp.target.finetune else 0) + (1 if continued else 0)
    search_batches = len(exp.latent.dims) if exp.search.mode == "exhaustive" else search_dims(exp.latent.dims)
    sweep_params = 2 if not exp.physics else len(exp.physics)
    target_starts = target_agents * s.target + finetuned + (s.source if continued else 0)
    return [
        StageCost("native-source", s.source * b.native_source, s.source * b.native_source,
                  s.source * evals(b.native_source), f"{s.source} native agents", 1, s.source),
        StageCost("random-baseline", 0, 0, exp.random_baseline_episodes * horizon, "random policy episodes"),
        StageCost("action-dataset", 0, 0, exp.latent.dataset_episodes * horizon, "best native's rollouts"),
        StageCost("search", dims * s.source * b.latent_source, dims * s.source * decided,
                  dims * s.source * evals(b.latent_source), f"up to {dims} dims x {s.source} seeds", search_batches,
                  dims * s.source),
        StageCost("target", target_agents * s.target * b.target + finetuned * b.finetune + continued_upper,
                  target_agents * s.target * b.target + finetuned * b.finetune + continued,
                  target_agents * s.target * evals(b.target) + finetuned * evals(b.finetune),
                  f"{target_agents} agents x {s.target} seeds, {finetuned} fine-tuning runs"
                  + (f", {s.source} k~* search agents continued" if continued_upper else ""), target_batches,
                  target_starts),
        StageCost("sweeps", 0, 0, swept * sweep_params * exp.sweeps.points * exp.sweeps.episodes * horizon,
                  f"{swept} agents x {sweep_params} params x {exp.sweeps.points} values"),
    ]


def _startup_cpu_in_fresh_process(experiment: Dict) -> float:
    """A Ray task in a worker of its own: a trial's start-up, its CPU seconds since the process began."""
    import salas_ray.envs  # noqa: F401  (what a trial imports)
    from salas_ray.pipeline.config import config_from_dict
    from salas_ray.pipeline.trials import td3_config

    algo = td3_config(config_from_dict(experiment), physics="source").debugging(seed=0).build_algo()
    spent = time.process_time()
    algo.stop()
    return spent


def trial_startup_cpu_s(exp: ExperimentConfig) -> float:
    """The CPU seconds a fresh trial process of `exp` spends before its first step: a new Ray
    worker imports what a trial imports and builds the config's TD3 (as `td3.CPU_S_STARTUP`
    counts it in a trial's first result). Needs Ray up."""
    import ray

    task = ray.remote(num_cpus=1, max_calls=1)(_startup_cpu_in_fresh_process)  # max_calls=1: a process of its own
    return float(ray.get(task.remote(exp.to_dict())))


def measure_throughput(exp: ExperimentConfig, steps: int = 2000, startup: bool = True) -> Dict[str, float]:
    """{"train", "rollout", "startup_cpu_s"}: env steps/s of one TD3 trial of `exp` on one core
    (torch 1 thread), and a trial's start-up CPU seconds (`trial_startup_cpu_s`; None with
    `startup=False`: it takes a fresh process, seconds of wall time, so it is measured only when asked).

    train: the median of TRAIN_CHUNKS iterations of `steps` env steps, each step with its
    gradient update (after a short warm-up and one iteration); rollout: one evaluation round of the config's own size (its
    `evaluation.episodes`, in its `evaluation.lockstep`), timed after a warm-up round, since
    lockstep's rate grows with the episodes stepped together.
    """
    import ray
    import torch
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED

    from salas_ray.pipeline.trials import td3_config

    torch.set_num_threads(1)
    if not ray.is_initialized():
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    config = (td3_config(exp, physics="source")
              .debugging(seed=0)  # a throughput needs no fresh seed (nor TD3's warning that it drew one)
              .training(num_steps_sampled_before_learning_starts=min(500, steps // 2))
              .reporting(min_sample_timesteps_per_iteration=steps)
              .evaluation(evaluation_interval=10**9, evaluation_duration=exp.evaluation.episodes,
                          evaluation_duration_unit="episodes"))
    algo = config.build_algo()
    try:
        algo.train()  # the warm-up and the first updates (allocations)
        rates = []
        for _ in range(TRAIN_CHUNKS):  # a noisy machine's one iteration can be off by a third
            start = time.perf_counter()
            algo.train()
            rates.append(steps / (time.perf_counter() - start))
        train = statistics.median(rates)
        algo.eval_env_runner.sample(num_episodes=exp.evaluation.episodes)  # a round to warm up: lockstep builds its envs
        algo.eval_env_runner.get_metrics()
        start = time.perf_counter()
        evaluated = algo.evaluate()
        rollout = evaluated[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED] / (time.perf_counter() - start)
    finally:
        algo.stop()
    return {"train": train, "rollout": rollout, "startup_cpu_s": trial_startup_cpu_s(exp) if startup else None,
            "mkl_preload": mkl_kernels.active()}  # which MKL kernels the rates were measured with


def plan(exp: ExperimentConfig, throughput: Optional[Dict[str, float]], decide_at: float = DECIDE_AT) -> Dict:
    """The plan as strict-JSON-able data: per stage and in all, with core-hours (training at
    throughput["train"] env steps/s, rollouts at throughput["rollout"], and each trial started
    paying throughput["startup_cpu_s"] CPU seconds where that is given) where those are known."""
    throughput = throughput or {}
    # What the config asks for: a stage upstream of those runs too, but costs nothing once complete
    # (a subset of stages is run on finished upstream stages, often taken with --from).
    asked = exp.stages or stage_table.NAMES
    rows = [r for r in stage_costs(exp, decide_at) if r.stage in asked]

    def hours(train_steps: int, rollout_steps: int, starts: int) -> Optional[float]:
        if not throughput.get("train") or (rollout_steps and not throughput.get("rollout")):
            return None
        return (train_steps / throughput["train"] + (rollout_steps / throughput["rollout"] if rollout_steps else 0)
                + starts * (throughput.get("startup_cpu_s") or 0.0)) / 3600

    stages = [{**vars(r), "core_hours_upper": hours(r.train_upper, r.rollout_steps, r.trial_starts),
               "core_hours_expected": hours(r.train_expected, r.rollout_steps, r.trial_starts)} for r in rows]
    total = {key: sum(r[key] for r in stages) for key in ("train_upper", "train_expected", "rollout_steps",
                                                          "trial_starts")}
    if {"search", "target"} <= {r["stage"] for r in stages}:  # the continuation finishes search budgets
        total["train_upper"] -= continuation(exp, decided=0)[1]  # its upper bound (no matter `decided`)
    total.update(core_hours_upper=hours(total["train_upper"], total["rollout_steps"], total["trial_starts"]),
                 core_hours_expected=hours(total["train_expected"], total["rollout_steps"], total["trial_starts"]))
    return {"experiment": exp.name, "env": exp.env, "decide_at": decide_at, "throughput": throughput,
            "stages": stages, "total": total}


def format_plan(p: Dict) -> List[str]:
    tp = p["throughput"]
    fmt_h = lambda h: "" if h is None else f"{h:,.1f}"  # noqa: E731
    shown = ", ".join(f"{kind} {tp[kind]:,.0f}" for kind in ("train", "rollout") if tp.get(kind))
    if tp.get("startup_cpu_s"):
        shown += f"; a trial's start-up {tp['startup_cpu_s']:.1f} CPU s"
    if tp.get("mkl_preload") is not None:
        shown += f"; MKL's preload {'in' if tp['mkl_preload'] else 'not in'} (resources.mkl_kernels)"
    lines = [f"plan of {p['experiment']} ({p['env']}): TD3 env steps per stage; upper = the most it can take, "
             f"expected = with early stop, search decisions at {p['decide_at']:.0%} of the latent budget",
             f"throughput (env steps/s of one trial on one core): {shown or 'not given'}",
             f"{'stage':<16}{'train (upper)':>15}{'train (expected)':>18}{'rollout steps':>15}"
             f"{'core-h upper':>14}{'core-h expected':>17}   what"]
    for r in p["stages"] + [{**p["total"], "stage": "total", "what": ""}]:
        lines.append(f"{r['stage']:<16}{r['train_upper']:>15,}{r['train_expected']:>18,}{r['rollout_steps']:>15,}"
                     f"{fmt_h(r['core_hours_upper']):>14}{fmt_h(r['core_hours_expected']):>17}   {r['what']}")
    if p["total"]["train_upper"] < sum(r["train_upper"] for r in p["stages"]):
        lines.append("(the total's upper bound counts the search and the continuation of its k~* agents in target "
                     "once: together they take at most the search's upper bound)")
    return lines
