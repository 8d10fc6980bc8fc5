"""What a TD3 trial reports that SALAS reads, and the console table that shows it."""

from __future__ import annotations

from typing import Dict, Optional

EVAL_STEP = "evaluation/env_steps_sampled_lifetime_at_evaluation"
EVAL_RETURN = "evaluation/env_runners/episode_return_mean"
STEPS = "env_runners/num_env_steps_sampled_lifetime"


def progress_reporter(extra_metrics: Optional[Dict[str, str]] = None):
    """Tune's console table with the columns a SALAS user watches (trial names carry the agent
    and latent dim, e.g. latent3_seed7): seed, env steps, eval return, time.

    Shown when Tune's classic output is on (`salas run` sets RAY_AIR_NEW_OUTPUT=0).
    """
    from ray import tune

    return tune.CLIReporter(
        parameter_columns={"seed": "seed"},
        metric_columns={STEPS: "env steps", EVAL_RETURN: "eval return", **(extra_metrics or {}),
                        "time_total_s": "time (s)"},
        max_report_frequency=30,
    )
