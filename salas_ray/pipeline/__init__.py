"""The SALAS pipeline: experiment configs, the stages that run them, resume, reuse and plans."""

from salas_ray.pipeline.config import STAGES, ConfigError, ExperimentConfig, load_config, parse_overrides

__all__ = ["STAGES", "ConfigError", "ExperimentConfig", "load_config", "parse_overrides"]
