# rl-ftc: a student with memory, cloned from ppc-ftc, taught by the privileged oracle (DAgger),
# fine-tuned with PPO (read by experiments/train.py; the phases: experiments/distill.py)
algo: rl-ftc
scenario: standard          # training mix of nominal / loe / stuck / compound episodes
history_steps: 16           # past steps of (command, command, pitch acceleration): 0.16 s of response
# -- distillation (experiments/distill.py)
distill_envs: 256           # aircraft flown together while collecting
bc_steps: 1000              # steps of ppc-ftc flying them: 256 000 cloning labels
dagger_iterations: 8
dagger_steps: 1000          # steps per DAgger round: 256 000 oracle labels each
dagger_beta: 0.5            # first round: half the episodes flown by the oracle, down to 0
fit_steps: 400              # Adam steps per fit, over all labels so far (~10 ms each here)
fit_batch_size: 1024
fit_learning_rate: 1.0e-3
# -- PPO fine-tuning of the student (the same settings as ppo.yaml but gentler)
n_envs: 32
n_timesteps: 250000        # the shipped seeds; in seeds 0 and 1, 1 M steps never beat the distilled student
policy: MlpPolicy
n_steps: 256
batch_size: 1024
n_epochs: 5
learning_rate: 3.0e-5       # small: refine the distilled law, do not relearn it
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.1
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
normalize_obs: true         # statistics fixed from the cloning data (distill), then updated slowly
normalize_reward: true
policy_kwargs:
  net_arch: [256, 256]
  log_std_init: -3.0        # exploration noise ~0.05 of the travel: the student is already good
  ortho_init: true
