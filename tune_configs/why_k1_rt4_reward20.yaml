# Issue 26, run 4: the reward constant. The paper states c = 20 for RT20 and nothing for RT4/8; we
# use c = k (the authors' precursor code, SPEC section 9). Here c = 20 on RT4, at the RT4
# reproduction's 1/4 scale (reproduce_rt4.yaml: native 50k, latent 25k, warm-up 2.5k, 10 episodes
# every 2.5k), with its own natives (the reward changes what they learn), through the search.
# At c = 4 the random policy's action cost is 800 of r_random's 1635; at c = 20 distance dominates.
# Run:  salas run tune_configs/why_k1_rt4_reward20.yaml --storage-path ~/salas_results
name: why_k1_rt4_reward20
env: salas/ReacherTracker4-v3
env_config: {reward_scale: 20}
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
