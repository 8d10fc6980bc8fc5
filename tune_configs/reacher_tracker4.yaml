# App. D: ReacherTracker4-v3 (h = 600). Native agents 200k steps; latent agents half as many.
# Decision: target-distribution and fine-tuning agents get the latent budget too.
_paper_protocol: &paper_protocol
  every: 10000
  episodes: 100
_paper_seeds: &paper_seeds
  source: 10
  target: 20
  finetune_per_agent: 5
_half: &half 100000

name: reacher_tracker4
env: salas/ReacherTracker4-v3
evaluation: *paper_protocol
seeds: *paper_seeds
budgets: {native_source: 200000, latent_source: *half, target: *half, finetune: *half}
latent:
  dims: [1, 2, 3, 4]
td3:
  preset: reacher_tracker
