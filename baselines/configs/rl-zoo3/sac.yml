# rl-zoo3 hyperparameters for the otter_gym env (the same settings as baselines/configs/sac.yaml,
# without its command-response history, which `otter-gym train` adds as a vector wrapper):
#   python -m rl_zoo3.train --algo sac --env otter_gym/TwinOtterPitch-v0 --gym-packages otter_gym \
#       --conf-file baselines/configs/rl-zoo3/sac.yml
otter_gym/TwinOtterPitch-v0:
  env_kwargs:
    scenario: standard
  n_envs: 16
  n_timesteps: !!float 8e5
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 800000
  learning_starts: 20000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 2
  ent_coef: 'auto'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-3.0)"
