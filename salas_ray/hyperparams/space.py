"""The `tune:` section of a config (`salas tune`): a search space over dotted config keys.

    tune:
      space:
        td3.training.actor_lr: {loguniform: [1.0e-4, 3.0e-3]}
        td3.training.train_batch_size_per_learner: {choice: [64, 128, 256]}
        td3.hiddens: {choice: [[64, 64], [256, 256]]}

Keys are td3.* fields of the experiment config, or td3.training.<a TD3Config.training()
argument>: only those change how a tuned agent learns. Every mistake fails here, in
load_config (before Ray starts), with a message naming the key, the problem and the fix.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any, Dict, List, Sequence, Tuple

import yaml

from salas_ray.pipeline.config import (
    TD3,
    TD3_FIELDS,
    ConfigError,
    ExperimentConfig,
    did_you_mean,
    set_dotted,
    training_arguments,
)

DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")
ALGORITHMS = ("optuna", "random", "grid")
SCHEDULERS = ("asha", "none")
OBJECTIVES = ("median_final", "median_auc")  # salas_ray.hyperparams.objective computes them
_FORMS = "{uniform: [lo, hi]}, {loguniform: [lo, hi]}, {randint: [lo, hi]} or {choice: [a, b, ...]}"


def _fail(key: str, message: str) -> None:
    raise ConfigError(f"tune.{key}: {message}")


@dataclass(frozen=True)
class Param:
    """One searched key: `kind` is one of DISTRIBUTIONS, `args` its (lo, hi) or its choices."""

    key: str
    kind: str
    args: Tuple[Any, ...]

    def domain(self):
        """Tune's search-space object (a choice of lists is offered as their YAML text, since
        Optuna's categoricals take scalars only; `decode` turns it back)."""
        from ray import tune

        if self.kind == "choice":
            return tune.choice([encode_choice(v) for v in self.args])
        lo, hi = self.args
        if self.kind == "randint":
            return tune.randint(lo, hi + 1)  # Tune's upper bound is exclusive; the YAML's is not
        return tune.loguniform(lo, hi) if self.kind == "loguniform" else tune.uniform(lo, hi)

    def grid(self):
        from ray import tune

        return tune.grid_search([encode_choice(v) for v in self.args])

    def decode(self, value: Any) -> Any:
        if self.kind == "choice":
            return {encode_choice(v): v for v in self.args}.get(value, value)
        return value

    def candidates(self) -> List[Any]:
        """Values whose validity stands for the whole range: its bounds, or every choice."""
        return list(self.args)


def encode_choice(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return yaml.safe_dump(value, default_flow_style=True).strip()


def check_key(key: str) -> None:
    """`key` must name a td3.* field, or a td3.training.<TD3Config.training argument>."""
    parts = key.split(".")
    fields = [f.name for f in dataclasses.fields(ExperimentConfig)]
    if parts[0] not in fields:
        _fail(f"space.{key}", f"unknown key: {parts[0]!r} is not a field of the experiment config"
                              f"{did_you_mean(parts[0], fields)}; search td3.* keys, e.g. td3.training.actor_lr")
    if parts[0] != "td3":
        _fail(f"space.{key}", "does not change how a tuned agent learns; search td3.* keys "
                              "(td3.training.<TD3Config.training argument>, td3.hiddens, ...)")
    td3_fields = [f.name for f in dataclasses.fields(TD3)]
    if len(parts) < 2 or parts[1] not in td3_fields:
        name = parts[1] if len(parts) > 1 else ""
        _fail(f"space.{key}", f"unknown key: td3 has no field {name!r}{did_you_mean(name, td3_fields)}; "
                              f"td3 fields: {', '.join(td3_fields)}")
    if parts[1] == "training":
        _check_training_key(key, parts)
    elif len(parts) > 2:
        _fail(f"space.{key}", f"td3.{parts[1]} has no sub-keys; search td3.{parts[1]} itself")


def _check_training_key(key: str, parts: List[str]) -> None:
    allowed = training_arguments()
    if len(parts) != 3:
        _fail(f"space.{key}", "expected td3.training.<argument>, e.g. td3.training.actor_lr "
                              "(a whole dict such as replay_buffer_config is one choice)")
    name = parts[2]
    if name in TD3_FIELDS:
        _fail(f"space.{key}", f"is set by {TD3_FIELDS[name]}; search that key instead")
    if name not in allowed:
        _fail(f"space.{key}", f"unknown key: not a TD3Config.training() argument"
                              f"{did_you_mean(name, sorted(allowed))}")


def parse_param(key: str, spec: Any) -> Param:
    """{kind: args} -> a Param, with bounds and choices checked."""
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        merged = isinstance(spec, dict) and len(spec) > 1 and set(spec) <= set(DISTRIBUTIONS)
        hint = (" (a key=value override merges into the config's spec of this key: override it with the "
                "same distribution, or change it in the YAML)") if merged else ""
        _fail(f"space.{key}", f"expected one of {_FORMS}, got {spec!r}{hint}")
    kind, args = next(iter(spec.items()))
    if kind != "choice" and isinstance(args, list):
        args = [_number(v) for v in args]
    if kind == "choice":
        if not isinstance(args, list) or len(args) < 2:
            _fail(f"space.{key}", f"a choice needs at least two values, got {args!r}; a single value is not "
                                  "searched: set it in the config (e.g. under td3.training) instead")
        if len({encode_choice(v) for v in args}) != len(args):
            _fail(f"space.{key}", f"the choices repeat a value: {args!r}; list each value once")
        return Param(key, kind, tuple(args))
    if (not isinstance(args, list) or len(args) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in args)):
        _fail(f"space.{key}", f"{kind} expects [lo, hi] (two numbers), got {args!r}")
    lo, hi = args
    if lo >= hi:
        _fail(f"space.{key}", f"{kind} range [{lo}, {hi}] has lo >= hi; write it as [lo, hi] with lo < hi")
    if kind == "loguniform" and lo <= 0:
        _fail(f"space.{key}", f"loguniform needs lo > 0 (the log of {lo} is undefined); use a positive lower "
                              "bound, or uniform")
    if kind == "randint" and not all(isinstance(v, int) for v in args):
        _fail(f"space.{key}", f"randint expects integer bounds, got {args!r}; use uniform for real values")
    return Param(key, kind, (lo, hi))


def _number(value: Any) -> Any:
    """YAML 1.1 reads 1e-4 (no dot) as a string: take it as the number it means."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    return value


def flatten_space(space: Dict[str, Any], prefix: str = "") -> Dict[str, Any]:
    """Dotted keys for a space written nested (as a `tune.space.td3.training.tau=...` override makes it)."""
    flat: Dict[str, Any] = {}
    for key, spec in space.items():
        dotted = f"{prefix}{key}"
        if isinstance(spec, dict) and dotted in ("td3", "td3.training"):
            flat.update(flatten_space(spec, dotted + "."))
        else:
            flat[dotted] = spec
    return flat


def parse_space(space: Dict[str, Any]) -> List[Param]:
    """The `tune.space` mapping as checked Params (in the order written)."""
    space = flatten_space(space or {})
    if not space:
        _fail("space", "is empty: name at least one key to search, e.g. "
                       "td3.training.actor_lr: {loguniform: [1.0e-4, 3.0e-3]}")
    params = []
    for key, spec in space.items():
        check_key(str(key))
        params.append(parse_param(str(key), spec))
    return params


def apply_params(exp_dict: Dict[str, Any], values: Dict[str, Any]) -> Dict[str, Any]:
    """A copy of an experiment config's dict form with dotted `values` set in it."""
    out = copy.deepcopy(exp_dict)
    for key, value in values.items():
        set_dotted(out, key, copy.deepcopy(value))
    return out


def validate_tune(config: ExperimentConfig) -> None:
    """Every check of `config.tune` that needs no Ray (run by pipeline.config.validate, where
    salas_ray.hyperparams registers it)."""
    tune = config.tune
    if tune is None:
        return
    for name, allowed in (("algorithm", ALGORITHMS), ("scheduler", SCHEDULERS), ("objective", OBJECTIVES)):
        value = getattr(tune, name)
        if value not in allowed:
            _fail(name, f"unknown {name} {value!r}{did_you_mean(str(value), allowed)}; allowed: {', '.join(allowed)}")
    for name in ("num_samples", "seeds", "budget"):
        if getattr(tune, name) < 1:
            _fail(name, f"must be >= 1, got {getattr(tune, name)}")
    params = parse_space(tune.space)
    if tune.algorithm == "grid":
        ranged = [p.key for p in params if p.kind != "choice"]
        if ranged:
            what = "is a range" if len(ranged) == 1 else "are ranges"
            _fail("algorithm", f"grid tries listed values only, but {', '.join(ranged)} {what}; "
                               "write each as {choice: [...]} or use algorithm: optuna or random")
    for param in params:
        for value in param.candidates():
            _check_value(config, param, value)
    _check_budget(config, params)
    if tune.latent_dim is not None:
        from salas_ray.pipeline.config import native_action_dim

        k = native_action_dim(config.env, config.env_config)
        if not 1 <= tune.latent_dim <= k:
            _fail("latent_dim", f"{tune.latent_dim} is not in 1..{k} (the native action dimension of {config.env}); "
                                "pick a latent dim of latent.dims, or null to tune the native agent")


def _check_value(config: ExperimentConfig, param: Param, value: Any) -> None:
    """`value` at `param.key` must give a valid config (types, td3 checks)."""
    from salas_ray.pipeline.config import validate_td3, config_from_dict

    try:
        candidate = config_from_dict(apply_params(config.to_dict(), {param.key: value}))
        validate_td3(candidate.td3)
    except ConfigError as err:
        _fail(f"space.{param.key}", f"the value {value!r} gives an invalid config ({err}); fix the range or choices")
    name = param.key.split(".")[-1]
    if not param.key.startswith("td3.training.") or param.kind == "choice":
        return
    from salas_ray.td3 import TD3Config

    default = getattr(TD3Config(), name, None)
    if default is not None and (isinstance(default, bool) or not isinstance(default, (int, float))):
        _fail(f"space.{param.key}", f"{name} is not a number (default {default!r}); search it with {{choice: [...]}}")
    if isinstance(default, int) and param.kind != "randint":
        _fail(f"space.{param.key}", f"{name} takes integers (default {default}); search it with "
                                    "{randint: [lo, hi]} or {choice: [...]}")


def _check_budget(config: ExperimentConfig, params: Sequence[Param]) -> None:
    """Each seed's budget must be above the warm-up (no learning happens before it ends), at
    least one evaluation interval, and a whole number of them (else it trains to the next)."""
    from salas_ray.pipeline.trials import td3_config

    key = "td3.training.num_steps_sampled_before_learning_starts"
    warmups = [p.candidates() for p in params if p.key == key]
    warmup = max(warmups[0]) if warmups else td3_config(config).num_steps_sampled_before_learning_starts
    if config.tune.budget <= warmup:
        _fail("budget", f"{config.tune.budget} env steps is not above the warm-up of {warmup} random steps "
                        f"({key.split('.', 2)[-1]} of the resolved TD3 config): no config would learn; raise "
                        f"tune.budget or lower {key}")
    if config.tune.budget < config.evaluation.every:
        _fail("budget", f"{config.tune.budget} env steps is below one evaluation interval (evaluation.every="
                        f"{config.evaluation.every}), so no config would be evaluated within it; raise tune.budget "
                        "or lower evaluation.every")
    budget, every = config.tune.budget, config.evaluation.every
    if budget % every:  # as stage_table.check_budgets for the pipeline's budgets
        below, above = budget // every * every, (budget // every + 1) * every
        _fail("budget", f"{budget} env steps is not a multiple of evaluation.every ({every}): a seed evaluates every "
                        f"{every} env steps and stops at the first evaluation at or past its budget, so it would "
                        f"train {above}; make it {above} or {below} (or change evaluation.every)")
