# Issue 26, run 3: K without 1. The paper lists no K for App. D and starts RT20's at 3; SPEC
# section 9 decides K = 1..k for RT4 and makes K without 1 the reported ablation: this is it,
# on run 1's natives (--from), with the binary search (K = 2, 3, 4: dim 3 first).
# Run:  salas run tune_configs/why_k1_rt4_k234.yaml --storage-path ~/salas_results \
#           --from ~/salas_results/why_k1_rt4_paper_natives
name: why_k1_rt4_k234
env: salas/ReacherTracker4-v3
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, report]
evaluation: {every: 5000, episodes: 10}
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 200000, latent_source: 100000, target: 100000, finetune: 100000}
latent:
  dims: [2, 3, 4]
resources: {cpus_per_trial: 0.4}
td3:
  preset: reacher_tracker
