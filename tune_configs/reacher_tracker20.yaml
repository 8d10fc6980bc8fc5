# SALAS on ReacherTracker20-v3 (paper section 5): 20 links, K = (3, 6, ..., 20), 2M steps.
_paper_protocol: &paper_protocol    # evaluation every 10k steps over 100 deterministic episodes
  every: 10000
  episodes: 100
_paper_seeds: &paper_seeds          # 10 seeds in M_source, 20 in p_M, 5 fine-tunes per agent
  source: 10
  target: 20
  finetune_per_agent: 5
_budget: &budget 2000000

name: reacher_tracker20
env: salas/ReacherTracker20-v3
evaluation: *paper_protocol
seeds: *paper_seeds
budgets: {native_source: *budget, latent_source: *budget, target: *budget, finetune: *budget}
latent:
  dims: [3, 6, 9, 12, 15, 18, 20]
  dataset_episodes: 1000
td3:
  preset: reacher_tracker           # gamma 0.98, buffer 1e6, batch 128, lr 1e-3, Normal(0.1)
