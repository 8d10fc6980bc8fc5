# Tuning TD3 on ReacherTracker4-v3 (App. D's env, h = 600), starting from the authors' preset:
# `salas tune tune_configs/tune_reacher_tracker4.yaml`. 32 configs x 3 seeds x 50k env steps
# (about 4.8M env steps in all, minus what ASHA stops early); benchmarks/experiments/tune_reacher_tracker4.py
# then compares the best config with the preset on fresh seeds.
_protocol: &protocol
  every: 5000
  episodes: 20

name: tune_reacher_tracker4
env: salas/ReacherTracker4-v3
evaluation: *protocol
latent:
  dims: [1, 2, 3, 4]
td3:
  preset: reacher_tracker
  training:
    num_steps_sampled_before_learning_starts: 5000   # a tenth of the budget (the preset's 10k is a fifth)
tune:
  space:
    td3.training.actor_lr: {loguniform: [1.0e-4, 3.0e-3]}
    td3.training.critic_lr: {loguniform: [1.0e-4, 3.0e-3]}
    td3.training.train_batch_size_per_learner: {choice: [64, 128, 256]}
    td3.training.tau: {uniform: [0.001, 0.02]}
    td3.training.gamma: {choice: [0.95, 0.98, 0.99]}
    td3.training.exploration_noise_sigma: {uniform: [0.05, 0.3]}
  algorithm: optuna
  scheduler: asha
  num_samples: 32
  seeds: 3
  budget: 50000
  objective: median_final
  latent_dim: null   # or a k~ (1..4): tune a latent agent; needs latent_spaces.npz from `salas run`
