# Issue 26, run 1: is the scaled native budget why SALAS picks k~* = 1 on ReacherTracker4?
# App. D's budgets exactly (native 200k, warm-up 10k, latent 100k), K = 1..4 (SPEC section 9),
# the paper-exact defaults (unit box, fp32, c = k), only fewer seeds and a cheaper protocol:
#   seeds       10 source -> 5 (the issue's floor)
#   evaluation  100 episodes every 10k -> 10 episodes every 5k
#   resources   0.4 CPU per trial: all 5 natives at once on 2 CPUs (changes no number)
# The natives here are shared (--from) by the exhaustive run (why_k1_rt4_exhaustive.yaml) and the
# K-without-1 run (why_k1_rt4_k234.yaml).
# Run:  salas run tune_configs/why_k1_rt4_paper_natives.yaml --storage-path ~/salas_results
name: why_k1_rt4_paper_natives
env: salas/ReacherTracker4-v3
stages: [native-source, random-baseline, action-dataset, latent-spaces, threshold, search, report]
evaluation: {every: 5000, episodes: 10}
seeds: {source: 5, target: 5, finetune_per_agent: 1}
budgets: {native_source: 200000, latent_source: 100000, target: 100000, finetune: 100000}
latent:
  dims: [1, 2, 3, 4]
resources: {cpus_per_trial: 0.4}
td3:
  preset: reacher_tracker
