"""The experiment configs as package data: pyproject maps this folder to `salas_ray.tune_configs`,
so `salas run smoke` finds smoke.yaml from any folder (salas_ray/pipeline/config/shipped.py).
This folder stays the configs' one source of truth; nothing here is meant to be imported."""
