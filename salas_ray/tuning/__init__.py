"""`salas tune`: a hyperparameter search over TD3 configs, each config judged over several seeds.

- `salas_ray.pipeline.tune_space` (the config layer): the `tune:` section, checked in load_config;
- `objective`: a config's objective from its per-seed curves (median over seeds);
- `trainable`: one Tune trial = one sampled config, its seeds trained in lockstep;
- `run`: the Tuner (searcher, ASHA, resume); `outputs`: csv, best_config.yaml, figures;
- `cli`: the `salas tune` command.
"""
