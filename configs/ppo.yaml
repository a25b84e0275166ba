# PPO hyperparameters keyed by env id (rl-zoo3 style).  Units: timesteps are agent steps
# (5 Hz); env_kwargs are TransferAlignEnv keyword arguments (SI, radians).
alignenv/TransferAlign-v0:
  algo: PPO
  policy: MlpPolicy
  n_timesteps: 400000     # the committed default model: ~23 min on the 2-core machine
  n_envs: 2
  normalize: true          # VecNormalize on observations (rewards left as they are)
  env_kwargs:
    reward_mode: error     # trained best in studies/reward_modes.py (docs/agents.md)
  eval_freq: 20000         # agent steps (summed over envs) between evaluations
  eval_episodes: 4
  checkpoint_freq: 50000
  hyperparams:
    n_steps: 1024          # per env
    batch_size: 256
    n_epochs: 10
    gamma: 0.995
    gae_lambda: 0.95
    learning_rate: 3.0e-4
    clip_range: 0.2
    ent_coef: 0.0
    policy_kwargs:
      net_arch: [64, 64]

alignenv/TransferAlignFlex-v0:
  algo: PPO
  policy: MlpPolicy
  n_timesteps: 200000
  n_envs: 2
  normalize: true
  env_kwargs: {}
  eval_freq: 20000
  eval_episodes: 4
  checkpoint_freq: 50000
  hyperparams:
    n_steps: 1024
    batch_size: 256
    gamma: 0.995
    learning_rate: 3.0e-4
    policy_kwargs:
      net_arch: [64, 64]
