"""The experiment configs shipped with the package, by name: `salas run smoke` from any folder.

The repository's top-level `tune_configs/` stays the one source of truth (users launch from
it); pyproject's `package-dir` maps it to the subpackage `salas_ray.tune_configs`, so a wheel
carries the same YAMLs and an editable install reads them in place. A checkout used without
any install (the repository root on sys.path) has no such subpackage: its `tune_configs/` next
to `salas_ray/` is used instead.

A config argument is a path when that file exists (exactly as before names existed), else a
shipped name: `smoke` or `smoke.yaml`.
"""

from __future__ import annotations

import importlib.resources
import os
import pathlib
from importlib.resources.abc import Traversable
from typing import Dict, Optional

from salas_ray.pipeline.config.schema import ConfigError, did_you_mean

PACKAGE = "salas_ray.tune_configs"
SUFFIXES = (".yaml", ".yml")


def shipped_dir() -> Optional[Traversable]:
    """Where the shipped YAMLs are: the installed subpackage, else a checkout's tune_configs/."""
    try:
        return importlib.resources.files(PACKAGE)
    except ModuleNotFoundError:  # a bare checkout on sys.path (nothing installed)
        checkout = pathlib.Path(__file__).resolve().parents[3] / "tune_configs"
        return checkout if checkout.is_dir() else None


def shipped_configs() -> Dict[str, Traversable]:
    """{name: YAML file} of every shipped config, sorted by name (`smoke` for smoke.yaml)."""
    folder = shipped_dir()
    if folder is None:
        return {}
    files = {entry.name.rsplit(".", 1)[0]: entry for entry in folder.iterdir()
             if entry.is_file() and entry.name.endswith(SUFFIXES)}
    return dict(sorted(files.items()))


def summary(config: Traversable) -> str:
    """The one-line comment a config opens with ('' when it opens with something else)."""
    first = config.read_text().lstrip("\ufeff").split("\n", 1)[0].strip()
    return first.lstrip("#").strip() if first.startswith("#") else ""


def config_name(arg: str) -> Optional[str]:
    """The shipped-config name `arg` would be (`smoke.yaml` -> `smoke`); None for a path with a folder."""
    if not arg or os.sep in arg or (os.altsep and os.altsep in arg):
        return None
    for suffix in SUFFIXES:
        if arg.endswith(suffix):
            return arg[: -len(suffix)]
    return arg


def resolve_config(arg: str) -> str:
    """The YAML file a command's CONFIG argument means: an existing file as given, else the
    shipped config of that name; otherwise one ConfigError saying what exists."""
    if os.path.isfile(arg):
        return arg
    shipped = shipped_configs()
    name = config_name(arg)
    if name is not None and name in shipped:
        return os.fspath(shipped[name])
    names = ", ".join(shipped) or "none (this install ships no configs)"
    if name is None:  # a path: say it is missing, and offer the shipped config of that file name
        base = config_name(os.path.basename(arg))
        hint = f"; did you mean the shipped config {base!r}? Give its name alone, from any folder (salas run {base})" \
            if base in shipped else "; give an existing YAML file, or a shipped config by name (`salas configs`)"
        raise ConfigError(f"config file {arg!r} does not exist{hint}")
    raise ConfigError(f"{arg!r} is neither a config file nor a shipped config{did_you_mean(name, list(shipped))}; "
                      f"shipped configs: {names} (`salas configs` says what each is), or give the path of a YAML file")
