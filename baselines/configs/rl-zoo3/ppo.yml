# rl-zoo3 hyperparameters for the otter_gym env (the same settings as baselines/configs/ppo.yaml):
#   python -m rl_zoo3.train --algo ppo --env otter_gym/TwinOtterPitch-v0 --gym-packages otter_gym \
#       --conf-file baselines/configs/rl-zoo3/ppo.yml
# rl-zoo3 builds its own vector env of single envs (slower than `otter-gym train`, which steps the
# native batched env); tests/test_learned.py runs this file for a few thousand steps.
otter_gym/TwinOtterPitch-v0:
  env_kwargs:
    scenario: standard
  n_envs: 32
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-1.0, ortho_init=True)"
