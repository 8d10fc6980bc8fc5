name: reproduce_rt4
env: salas/ReacherTracker4-v3
env_config: {}
physics: {}
storage_path: /root/salas_results/rt4_stage_generic
stages:
- native-source
- random-baseline
- action-dataset
- latent-spaces
- threshold
- search
- target
- sweeps
- report
random_baseline_episodes: 100
checkpoint_every: 10
seed: 0
evaluation:
  every: 2500
  episodes: 10
  lockstep: exact
seeds:
  source: 5
  target: 5
  finetune_per_agent: 1
budgets:
  native_source: 50000
  latent_source: 25000
  target: 25000
  finetune: 25000
latent:
  dims:
  - 1
  - 2
  - 3
  - 4
  method: pca
  autoencoder:
    hidden:
    - 64
    steps: 20000
    batch_size: 256
    lr: 0.001
  scale: unit
  eps: 0.0001
  dataset_episodes: 200
  dataset_seed: 0
search:
  threshold_fraction: 0.9
  mode: binary
  criterion: time_to_beta
  early_stop: true
  speculative: false
  seeds_at_once: true
  min_seeds: null
target:
  native_plus_mu: false
  finetune: false
  extra_latent_dims:
  - 2
  hindsight: false
sweeps:
  points: 3
  episodes: 10
resources:
  cpus_per_trial: 1
  gpus_per_trial: 0
  memory_per_trial_mb: 1000
  max_concurrent_trials: null
  share_cpus: true
  mkl_kernels: false
td3:
  preset: reacher_tracker
  training:
    num_steps_sampled_before_learning_starts: 2500
  hiddens: null
  rollout_fragment_length: null
  precision: fp32
  kernels: mkl
  exact_resume: true
tune: null
tracking:
  mlflow: null
  wandb: null
