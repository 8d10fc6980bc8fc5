"""`salas tune`: a hyperparameter search over TD3 configs, each config judged over several seeds.

- `space`: the `tune:` section's search space, checked in load_config (`register_check`);
- `objective`: a config's objective from its per-seed curves (median over seeds);
- `trainable`: one Tune trial = one sampled config, its seeds trained in lockstep;
- `run`: the Tuner (searcher, ASHA, resume); `outputs`: csv, best_config.yaml, figures;
- `cli`: the `salas tune` command.
"""

from salas_ray.hyperparams.space import validate_tune
from salas_ray.pipeline.config import register_check

register_check("tune", validate_tune)
