# SAC hyperparameters keyed by env id.
alignenv/TransferAlign-v0:
  algo: SAC
  policy: MlpPolicy
  n_timesteps: 100000
  n_envs: 1
  normalize: true
  env_kwargs: {}
  eval_freq: 20000
  eval_episodes: 4
  checkpoint_freq: 50000
  hyperparams:
    learning_rate: 3.0e-4
    buffer_size: 100000
    batch_size: 256
    gamma: 0.995
    learning_starts: 2000
    train_freq: 4
    gradient_steps: 1
    policy_kwargs:
      net_arch: [64, 64]
