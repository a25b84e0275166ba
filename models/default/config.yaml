algo: PPO
policy: MlpPolicy
n_timesteps: 400000
n_envs: 2
normalize: true
env_kwargs:
  reward_mode: error
eval_freq: 20000
eval_episodes: 4
checkpoint_freq: 50000
hyperparams:
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
