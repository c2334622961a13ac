# PPO from scratch on otter_gym/TwinOtterPitch-v0 (rl-zoo3 style; read by experiments/train.py)
algo: ppo
scenario: standard          # training mix of nominal / loe / stuck / compound episodes
n_envs: 32                  # sub-environments of the native vector env
n_timesteps: 3000000
policy: MlpPolicy
n_steps: 256                # per sub-env per rollout: 8192 transitions per update
batch_size: 1024
n_epochs: 10
learning_rate: 3.0e-4
gamma: 0.99                 # horizon ~1 s at 100 Hz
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
