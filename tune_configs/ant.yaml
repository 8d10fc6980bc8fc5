# SALAS on Ant (Gymnasium's Ant-v5 body; the paper's Ant-v3 needs mujoco-py): K = 1..8, 2M steps.
_paper_protocol: &paper_protocol
  every: 10000
  episodes: 100
_paper_seeds: &paper_seeds
  source: 10
  target: 20
  finetune_per_agent: 5
_budget: &budget 2000000

name: ant
env: salas/Ant-v5
evaluation: *paper_protocol
seeds: *paper_seeds
budgets: {native_source: *budget, latent_source: *budget, target: *budget, finetune: *budget}
latent:
  dims: [1, 2, 3, 4, 5, 6, 7, 8]
td3:
  preset: ant                       # gamma 0.99, batch 100, [400, 300], updates per episode
