# Issue 26, run 2: every dim, not just the search's path. On run 1's natives (--from), every dim
# of K = 1..4 is trained with the same 5 seeds and the search's stopping rule (until its median
# reaches beta or passes t_native): search.mode exhaustive. search.json then holds t per dim with
# its bootstrap interval, the argmin of t, and the binary search's pick on the same times: App. B's
# "SALAS indeed selects the most data efficient k~", and whether t is unimodal in k~.
# Everything else is run 1's (why_k1_rt4_paper_natives.yaml): App. D's budgets, paper defaults.
# Run:  salas run tune_configs/why_k1_rt4_exhaustive.yaml --storage-path ~/salas_results \
#           --from ~/salas_results/why_k1_rt4_paper_natives
name: why_k1_rt4_exhaustive
env: salas/ReacherTracker4-v3
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, report]
evaluation: {every: 5000, episodes: 10}
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 200000, latent_source: 100000, target: 100000, finetune: 100000}
latent:
  dims: [1, 2, 3, 4]
search:
  mode: exhaustive
resources: {cpus_per_trial: 0.4}
td3:
  preset: reacher_tracker
