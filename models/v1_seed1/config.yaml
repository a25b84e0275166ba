algo: PPO
policy: MlpPolicy
n_timesteps: 0
n_envs: 2
normalize: true
env_kwargs:
  reward_mode: final_bound
  error_frame: instrument
  information_bound: true
paired_baseline: s_turn
pretrain:
  baseline: s_turn
  episodes: 32
  epochs: 300
  noise: 0.3
  seed: 72000
search:
  iterations: 12
  directions: 8
  top: 8
  episodes: 4
  sigma: 0.02
  step: 0.01
  workers: 2
  validate_every: 4
  validation_episodes: 32
  seed: 62000
  validation_seed: 82000
eval_freq: 20000
eval_episodes: 4
checkpoint_freq: 50000
hyperparams:
  n_steps: 2048
  batch_size: 256
  n_epochs: 5
  gamma: 1.0
  gae_lambda: 1.0
  learning_rate: 3.0e-05
  clip_range: 0.1
  target_kl: 0.02
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -1.5
