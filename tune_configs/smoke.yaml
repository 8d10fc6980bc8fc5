# The whole pipeline, every stage, on a real env with tiny budgets: minutes on a laptop.
# Same code path as the paper's configs; only the numbers are small.
_tiny_protocol: &tiny_protocol
  every: 500
  episodes: 2
_short_episodes: &short_episodes    # ReacherTracker4 with 100-step episodes
  horizon: 100
  max_episode_steps: 100

name: smoke
env: salas/ReacherTracker4-v3
env_config: *short_episodes
random_baseline_episodes: 10
evaluation: *tiny_protocol
seeds: {source: 2, target: 2, finetune_per_agent: 1}
budgets: {native_source: 3000, latent_source: 1500, target: 1500, finetune: 1000}
latent:
  dims: [1, 2, 4]
  dataset_episodes: 4
search:
  min_seeds: 1
sweeps: {points: 2, episodes: 2}
td3:
  preset: reacher_tracker
  hiddens: [64, 64]
  training:
    num_steps_sampled_before_learning_starts: 300
    train_batch_size_per_learner: 64
    replay_buffer_config: {capacity: 20000}
