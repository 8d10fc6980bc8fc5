# Issue 15: the whole SALAS pipeline on ReacherTracker8-v3 (App. D), scaled to fit about 90 minutes
# on a 2-core machine, like reproduce_rt4.yaml. Same code path, same env (h = 200), same TD3
# hyperparameters (the authors' ReacherTracker preset), the paper-exact defaults (unit latent box,
# fp32, exact resume); only the numbers below are smaller than in reacher_tracker8.yaml:
#   budgets    native 1M -> 50k, latent / target 500k -> 25k  (x 0.05; keeps the paper's 2:1 ratio)
#   warm-up    10k -> 2.5k random steps (5 % of the native budget, as reproduce_rt4)
#   seeds      10 source / 20 target -> 5 / 5 (the issue's floor)
#   evaluation 100 episodes every 10k -> 10 episodes every 2.5k
#   baselines  native + mu and fine-tuning left out (they would double the target stage's cost)
#   extra      latent-2 also trained in p_M (the paper's k~ for RT8), whatever the search picks
#   dataset    1000 -> 200 episodes of the best native agent (40k actions for an 8-dim PCA)
# `salas plan tune_configs/reproduce_rt8.yaml` prints its cost on this machine before it runs.
# Run:  python -m benchmarks.experiments.reproduce run --config tune_configs/reproduce_rt8.yaml
_protocol: &protocol
  every: 2500
  episodes: 10

name: reproduce_rt8
env: salas/ReacherTracker8-v3
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, target, sweeps, report]
evaluation: *protocol
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 50000, latent_source: 25000, target: 25000, finetune: 25000}
latent:
  dims: [1, 2, 3, 4, 5, 6, 7, 8]
  dataset_episodes: 200
target: {native_plus_mu: false, finetune: false, extra_latent_dims: [2]}
sweeps: {points: 3, episodes: 10}
td3:
  preset: reacher_tracker
  training:
    num_steps_sampled_before_learning_starts: 2500
