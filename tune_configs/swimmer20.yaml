# SALAS on Swimmer20-v3 (20 links, 19 motors): K = (10, ..., 18), 1M steps. The paper finds
# no latent space that beats native here, so the search should answer "none".
_paper_protocol: &paper_protocol
  every: 10000
  episodes: 100
_paper_seeds: &paper_seeds
  source: 10
  target: 20
  finetune_per_agent: 5
_budget: &budget 1000000

name: swimmer20
env: salas/Swimmer20-v3
evaluation: *paper_protocol
seeds: *paper_seeds
budgets: {native_source: *budget, latent_source: *budget, target: *budget, finetune: *budget}
latent:
  dims: [10, 12, 14, 16, 18]
td3:
  preset: swimmer                   # gamma 0.98, buffer 1e5, batch 64, OU(0.2), 16 steps/16 updates
