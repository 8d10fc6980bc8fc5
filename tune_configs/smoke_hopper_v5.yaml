# Bring your own env: the whole pipeline on Gymnasium's Hopper-v5 with a physics table declared
# here, the README's example. Tiny budgets (minutes); for a real run raise budgets, seeds and
# evaluation like the paper configs. `td3.preset: null`: the reference TD3 defaults.
_tiny_protocol: &tiny_protocol
  every: 500
  episodes: 2

name: smoke_hopper_v5
env: Hopper-v5
physics:
  torso_mass: {field: body_mass, names: [torso], range: [0.5, 2.0], mode: scale}
  friction:   {field: geom_friction, names: all, range: [0.5, 1.5], mode: scale}
  gravity:    {field: opt.gravity, range: [0.5, 2.0], mode: scale}
random_baseline_episodes: 10
evaluation: *tiny_protocol
seeds: {source: 2, target: 2, finetune_per_agent: 1}
budgets: {native_source: 3000, latent_source: 1500, target: 1500, finetune: 1000}
latent:
  dims: [1, 2]
  dataset_episodes: 4
sweeps: {points: 2, episodes: 2}
td3:
  preset: null
  hiddens: [64, 64]
  training:
    num_steps_sampled_before_learning_starts: 300
    train_batch_size_per_learner: 64
    replay_buffer_config: {capacity: 20000}
