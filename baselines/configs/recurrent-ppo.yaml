# RecurrentPPO (sb3-contrib) from scratch on otter_gym/TwinOtterPitch-v0 (read by experiments/train.py).
# An LSTM policy: it can remember how the aircraft answered its commands, which is how a
# hidden fault (a jammed or weakened segment) shows itself.
algo: recurrent-ppo
scenario: standard
n_envs: 32
n_timesteps: 1000000       # an LSTM step costs ~7x an MLP step here: 1 M steps is ~12 min on one core
policy: MlpLstmPolicy
n_steps: 256                # per sub-env per rollout: 8192 transitions per update, sequences of 256
batch_size: 2048
n_epochs: 10
learning_rate: 3.0e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
normalize_obs: true
normalize_reward: true
policy_kwargs:
  net_arch: [64]
  lstm_hidden_size: 64
  n_lstm_layers: 1
  shared_lstm: false
  enable_critic_lstm: true
  log_std_init: -1.0
  ortho_init: true
