# PPO residual on top of the reference policy PPCFTC (read by experiments/train.py)
algo: ppo-residual
scenario: standard
residual_scale: 0.1         # residual authority in normalised action units (see otter_gym.wrappers)
n_envs: 32
n_timesteps: 500000
policy: MlpPolicy
n_steps: 256
batch_size: 1024
n_epochs: 10
learning_rate: 1.0e-4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.1
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
normalize_obs: true
normalize_reward: true
policy_kwargs:
  net_arch: [128, 128]
  log_std_init: -2.0        # start close to the base controller
  ortho_init: true
