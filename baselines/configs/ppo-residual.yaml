# PPO residual on top of the reference policy PPCFTC (read by experiments/train.py)
algo: ppo-residual
scenario: standard
residual_scale: 0.3         # residual authority in normalised action units (otter_gym.wrappers):
                            # 0.1 with lr 1e-4 and log_std -2 learned nothing in 500k steps
                            # (validation success 0.906 = the base's); 0.3 reached 0.953
n_envs: 32
n_timesteps: 1500000
policy: MlpPolicy
n_steps: 256
batch_size: 1024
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
  net_arch: [128, 128]
  log_std_init: -1.0
  ortho_init: true
