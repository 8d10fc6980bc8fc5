# Best of 6 configs of tune_rt4_scaled by median_final over 2 seeds (config_89a93a33): objective -321.714
# Paste it over the experiment config's td3 keys (its training: is the whole td3.training).
td3:
  training:
    num_steps_sampled_before_learning_starts: 1000
    actor_lr: 0.0006466422717414558
    critic_lr: 0.001138731709216906
    train_batch_size_per_learner: 64
    tau: 0.013271988148266467
    gamma: 0.99
    exploration_noise_sigma: 0.14586037970644444
