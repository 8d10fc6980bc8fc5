# Issue 26, run 5: the precursor env's details. The authors' precursor env code differs from the
# paper's text in three ways (env_config variant: precursor, salas_ray/envs/reacher_tracker.py):
# the target laps every 200 steps (3 laps per 600-step RT4 episode, not 1), reset angles are
# uniform in [-0.2, 0.2] (not 0.1), and the reward's distance is the one before the step. At the
# RT4 reproduction's 1/4 scale (reproduce_rt4.yaml: native 50k, latent 25k, warm-up 2.5k, 10
# episodes every 2.5k), with its own natives (a different env), through the search.
# Run:  salas run tune_configs/why_k1_rt4_precursor.yaml --storage-path ~/salas_results
name: why_k1_rt4_precursor
env: salas/ReacherTracker4-v3
env_config: {variant: precursor}
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, report]
evaluation: {every: 2500, episodes: 10}
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 50000, latent_source: 25000, target: 25000, finetune: 25000}
latent:
  dims: [1, 2, 3, 4]
  dataset_episodes: 200
resources: {cpus_per_trial: 0.4}
td3:
  preset: reacher_tracker
  training:
    num_steps_sampled_before_learning_starts: 2500
