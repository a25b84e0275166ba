# PPO hyperparameters keyed by env id (rl-zoo3 style).  Units: timesteps are agent steps
# (5 Hz); env_kwargs are TransferAlignEnv keyword arguments (SI, radians).
alignenv/TransferAlign-v0: &v0
  algo: PPO
  policy: MlpPolicy
  # The committed default model: S-turn cloning, then the deterministic policy search
  # below; no PPO steps, because PPO fine-tuning never beat the cloned start on
  # validation seeds (docs/agents.md).  --n-timesteps N puts N PPO steps (with the
  # hyperparams below) between the cloning and the search.
  n_timesteps: 0
  n_envs: 2
  normalize: true          # VecNormalize on observations (rewards left as they are)
  env_kwargs:
    reward_mode: final_error   # -(e_T / 0.3 mrad)^2 at the last step: the evaluation's statistic
  paired_baseline: s_turn  # minus the S-turn's score on the same episode (docs/agents.md)
  pretrain:                # behaviour cloning of the S-turn before PPO (agents/pretrain.py)
    baseline: s_turn
    episodes: 32
    epochs: 300
    noise: 0.3
  search:                  # augmented random search on the actor (agents/search.py)
    iterations: 80
    directions: 8
    top: 8
    episodes: 4            # seeds 60000.. (4 per iteration, shared by all candidates)
    sigma: 0.02
    step: 0.01
    workers: 2
    validate_every: 5
    validation_episodes: 32  # seeds 80000-80031 select the iteration
  eval_freq: 20000         # agent steps (summed over envs) between evaluations
  eval_episodes: 4
  checkpoint_freq: 50000
  hyperparams:
    n_steps: 2048          # per env
    batch_size: 256
    n_epochs: 5
    gamma: 1.0             # finite horizon, time in the observation, reward at the end
    gae_lambda: 1.0        # Monte Carlo returns: the paired reward has little variance
    learning_rate: 3.0e-5  # small steps from the cloned policy (larger ones drifted away)
    clip_range: 0.1
    target_kl: 0.02
    ent_coef: 0.0
    policy_kwargs:
      net_arch: [64, 64]
      log_std_init: -1.5   # exploration std 0.22 around the cloned S-turn

# The realistic problem (issue 16/17): v0's pipeline (S-turn cloning, then the policy
# search) on v1, with the error in the slave's instrument frame (what it navigates with),
# the search maximising the flight's information bound (reward_mode final_bound: the
# reward study, docs/agents.md) and a short search (12 iterations at ~3 min each on v1).
# models/v1 is this config's run; models/v1_final_error the same pipeline with
# reward_mode final_error, no bound, 30 iterations validated every 5.
alignenv/TransferAlign-v1:
  <<: *v0
  env_kwargs:
    reward_mode: final_bound
    error_frame: instrument
    information_bound: true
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
