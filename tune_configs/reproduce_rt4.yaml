# Issue 8: the whole SALAS pipeline on ReacherTracker4-v3 (App. D), scaled to fit about 90 minutes
# on a 2-core machine.  Same code path, same env (h = 600), same TD3 hyperparameters (the authors'
# ReacherTracker preset: [256, 256], batch 128, gamma 0.98, Normal(0.1) exploration); only the
# numbers below are smaller than in reacher_tracker4.yaml:
#   budgets    native 200k -> 50k, latent / target 100k -> 25k  (x 0.25; keeps the paper's 2:1 ratio)
#   warm-up    10k -> 2.5k random steps (the same 5 % of the native budget as in the paper)
#   seeds      10 source / 20 target -> 5 / 5 (the issue's floor)
#   evaluation 100 episodes every 10k -> 10 episodes every 2.5k (4x finer in steps, 10x fewer episodes)
#   baselines  native + mu and fine-tuning left out (they would double the target stage's cost)
#   extra      latent-2 also trained in p_M (the paper's k~ for RT4), whatever the search picks
#   dataset    1000 -> 200 episodes of the best native agent (120k actions for a 4-dim PCA)
# Run:  salas run tune_configs/reproduce_rt4.yaml --storage-path ~/salas_results
#       (or python -m benchmarks.experiments.reproduce run; then ... publish DIR docs/results/reacher_tracker4)
_protocol: &protocol
  every: 2500
  episodes: 10

name: reproduce_rt4
env: salas/ReacherTracker4-v3
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, target, sweeps, report]
evaluation: *protocol
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 50000, latent_source: 25000, target: 25000, finetune: 25000}
latent:
  dims: [1, 2, 3, 4]
  dataset_episodes: 200
target: {native_plus_mu: false, finetune: false, extra_latent_dims: [2]}
sweeps: {points: 3, episodes: 10}
td3:
  preset: reacher_tracker
  training:
    num_steps_sampled_before_learning_starts: 2500
