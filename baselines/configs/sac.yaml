# SAC (SB3) from scratch on otter_gym/TwinOtterPitch-v0 (rl-zoo3 style; read by experiments/train.py).
# Off-policy: every transition is kept in a replay buffer and reused.  The env is cheap and the
# updates are not (one core), so one update per 8 transitions collected (16 sub-environments,
# 2 gradient steps per batch step) and a [128, 128] network.
algo: sac
scenario: standard
n_envs: 16                  # sub-environments of the native vector env
n_timesteps: 800000         # 100 k updates of batch 256: about 10 min on one core here
policy: MlpPolicy
learning_rate: 3.0e-4
buffer_size: 800000         # the whole run fits: nothing is forgotten
learning_starts: 20000      # uniform random actions first (early losses of control fill the buffer)
batch_size: 256
tau: 0.005
gamma: 0.99                 # horizon ~1 s at 100 Hz, as PPO's
train_freq: 1
gradient_steps: 2
ent_coef: auto
normalize_obs: true
normalize_reward: true      # a loss of control costs up to 2 000 in one step: unscaled, it swamps the critics
history_steps: 16           # the command–response history (otter_gym.wrappers.CommandHistoryVector)
policy_kwargs:
  net_arch: [128, 128]
  log_std_init: -3.0
