# Bring your own env: the whole pipeline on Gymnasium's Reacher-v5 with a physics table declared
# here (any MuJoCo env works the same way; `salas envs` lists the fields). Tiny budgets: minutes.
# No TD3 preset exists for Reacher-v5: `td3.preset: null` (what `auto` resolves to for a
# non-SALAS env) means the reference TD3 defaults, with the overrides under `training`.
_tiny_protocol: &tiny_protocol
  every: 500
  episodes: 2

name: smoke_reacher_v5
env: Reacher-v5
physics:                                      # name -> how to randomize it (Table 1 style)
  arm_mass: {field: body_mass, names: [body0, body1], range: [0.5, 2.0], mode: scale}
  damping:  {field: dof_damping, names: [joint0, joint1], range: [0.5, 3.0], mode: absolute}
  gear:     {field: actuator_gear, names: all, range: [0.75, 1.25], mode: scale}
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
