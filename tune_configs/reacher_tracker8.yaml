# App. D: ReacherTracker8-v3 (h = 200). Native agents 1M steps; latent agents half as many.
# Decision: target-distribution and fine-tuning agents get the latent budget too.
_paper_protocol: &paper_protocol
  every: 10000
  episodes: 100
_paper_seeds: &paper_seeds
  source: 10
  target: 20
  finetune_per_agent: 5
_half: &half 500000

name: reacher_tracker8
env: salas/ReacherTracker8-v3
evaluation: *paper_protocol
seeds: *paper_seeds
budgets: {native_source: 1000000, latent_source: *half, target: *half, finetune: *half}
latent:
  dims: [1, 2, 3, 4, 5, 6, 7, 8]
td3:
  preset: reacher_tracker
