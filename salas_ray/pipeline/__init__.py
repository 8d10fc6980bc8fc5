"""The SALAS pipeline: experiment configs and (next) the stages that run them."""

from salas_ray.pipeline.config import STAGES, ConfigError, ExperimentConfig, load_config, parse_overrides

__all__ = ["STAGES", "ConfigError", "ExperimentConfig", "load_config", "parse_overrides"]
