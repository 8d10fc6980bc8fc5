"""YAML to an ExperimentConfig: types checked and coerced, dotted overrides merged in.

YAML keys starting with "_" are ignored, so shared defaults can live under e.g.
`_reacher_defaults: &reacher` and be merged with `<<: *reacher`. Unknown keys and wrong types fail
with one message that names the key, the problem and the fix (with a did-you-mean for misspelt keys).
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Dict, List, Sequence, Union

import yaml

from salas_ray.pipeline.config.schema import ConfigError, ExperimentConfig, did_you_mean


def _fail(where: str, message: str) -> None:
    raise ConfigError(f"{where}: {message}")


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Check `value` against a type annotation, converting YAML's ints to floats where asked."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Union:
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], where)
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, dict):
            _fail(where, f"expected a mapping of {', '.join(f.name for f in dataclasses.fields(annotation))}, got {value!r}")
        return _build(annotation, value, where)
    if origin in (list, List):
        if not isinstance(value, (list, tuple)):
            _fail(where, f"expected a list, got {value!r}")
        return [_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, Dict):
        if not isinstance(value, dict):
            _fail(where, f"expected a mapping, got {value!r}")
        return dict(value)
    if annotation is bool:
        if not isinstance(value, bool):
            _fail(where, f"expected true or false, got {value!r}")
        return value
    if annotation in (int, float) and isinstance(value, str):
        try:  # YAML 1.1 reads 5e4 (no dot) as a string; budgets are often written so
            value = float(value)
        except ValueError:
            pass
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)  # 2e6 in YAML is a float
            _fail(where, f"expected an integer, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(where, f"expected a number, got {value!r}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            _fail(where, f"expected a string, got {value!r}")
        return value
    return value


def _build(cls, data: Dict[str, Any], where: str):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        if isinstance(key, str) and key.startswith("_"):
            continue  # anchor holders for shared defaults
        path = f"{where}.{key}" if where else str(key)
        if key not in fields:
            _fail(path, f"unknown key{did_you_mean(str(key), list(fields))}; allowed here: {', '.join(fields)}")
        kwargs[key] = _coerce(value, hints[key], path)
    missing = [n for n, f in fields.items() if n not in kwargs and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        _fail(where or "config", f"missing required key(s): {', '.join(missing)}")
    return cls(**kwargs)


def set_dotted(tree: Dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node = tree
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {part!r} is not a mapping")
    node[parts[-1]] = value


def parse_overrides(items: Sequence[str]) -> Dict[str, Any]:
    """["search.early_stop=false", "budgets.target=5e4"] -> a nested dict (values parsed as YAML)."""
    tree: Dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override {item!r}: expected key=value, e.g. budgets.target=50000")
        set_dotted(tree, key.strip(), yaml.safe_load(text))
    return tree


def merge(base: Dict[str, Any], update: Dict[str, Any]) -> Dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def config_from_dict(data: Dict[str, Any]) -> ExperimentConfig:
    """An ExperimentConfig from its dict form (type-checked; missing fields get their defaults)."""
    return _build(ExperimentConfig, data, "")
