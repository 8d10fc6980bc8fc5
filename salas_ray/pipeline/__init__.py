"""The SALAS pipeline: experiment configs, the stage table, the runner."""

from salas_ray.pipeline.config import ConfigError, ExperimentConfig, load_config, parse_overrides, register_check
from salas_ray.pipeline.stage_table import NAMES as STAGES
from salas_ray.pipeline.stage_table import check_stage_names, stage_of_folder
from salas_ray.pipeline.tracking import register_stage_names

register_check("stages", check_stage_names)
register_stage_names(stage_of_folder)  # tracking tags a trial run with its stage

__all__ = ["STAGES", "ConfigError", "ExperimentConfig", "load_config", "parse_overrides"]
