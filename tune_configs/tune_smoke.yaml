# `salas tune` end to end in a few minutes: the smoke config (tune_configs/smoke.yaml) plus a
# tune: section with a tiny budget. `salas tune tune_configs/tune_smoke.yaml --storage-path salas_results`
_tiny_protocol: &tiny_protocol
  every: 500
  episodes: 2
_short_episodes: &short_episodes    # ReacherTracker4 with 100-step episodes
  horizon: 100
  max_episode_steps: 100

name: tune_smoke
env: salas/ReacherTracker4-v3
env_config: *short_episodes
random_baseline_episodes: 10
evaluation: *tiny_protocol
seeds: {source: 2, target: 2, finetune_per_agent: 1}
budgets: {native_source: 3000, latent_source: 1500, target: 1500, finetune: 1000}
latent:
  dims: [1, 2, 4]
  dataset_episodes: 4
search:
  min_seeds: 1
sweeps: {points: 2, episodes: 2}
td3:
  preset: reacher_tracker
  hiddens: [64, 64]
  training:
    num_steps_sampled_before_learning_starts: 300
    train_batch_size_per_learner: 64
    replay_buffer_config: {capacity: 20000}
tune:
  space:
    td3.training.actor_lr: {loguniform: [1.0e-4, 3.0e-3]}
    td3.training.tau: {uniform: [0.001, 0.02]}
    td3.training.train_batch_size_per_learner: {choice: [32, 64]}
  algorithm: optuna
  scheduler: asha
  num_samples: 6
  seeds: 2
  budget: 1500          # env steps per seed: 3 evaluations, ASHA rungs at 500 and 1500
  objective: median_final
  latent_dim: null
