# rl-ftc at the tight levels (1 and 2): the shipped recipe with a third of its exploration noise.
# Measured at level 1 (docs/CONTROLLER.md 7.8): with log_std_init -2.9 (sigma 0.055 x scale 2 = 0.11 of
# the travel) the validation success fell from ppc-ftc's 0.771 to 0.70-0.76 over 1 M steps in all three
# seeds (and with the violation factor 1.0); the noise alone takes episodes out of an envelope of
# +-0.25 deg, and PPO learns from those. With -4.0 it stays at ppc-ftc's level.
# rl-ftc: a full-authority correction of ppc-ftc (its memory: the reference's filter and monitor),
# trained by PPO on a reward that prices chatter (read by experiments/train.py; the optional DAgger
# phase: experiments/distill.py)
# What ships is the reference unless training beats it: with selection confident_improvement the model
# kept in best/ is ppc-ftc itself (the correction zeroed) unless a validation scoring's paired interval
# lies above 0. Ten runs of this recipe (levels 1 and 2, seeds 0-4) never got there, and without the rule
# the level-1 models lost -0.011 [-0.024, +0.001] of compound on a fresh block (docs/CONTROLLER.md 7.8).
algo: rl-ftc
selection: confident_improvement
scenario: standard          # training mix of nominal / loe / stuck / compound episodes
residual_scale: 2.0         # a = clip(a_ref + 2 r): the learned part alone can command any action
history_steps: 0            # none: a 16-step command-response history measured no better, 4x the chatter
reward_weights: [0.5, 100.0, 1.0]  # (w_v, w_c, w_l): the chatter weight 1000x the env's, measured in
                            # docs/CONTROLLER.md 7.8 (the env's 0.1 left 2.8x ppc-ftc's chatter)
# -- optional DAgger from the privileged oracle before PPO (experiments/distill.py): off, because
#    measured it loses episodes the reference keeps (docs/CONTROLLER.md 7.8)
dagger_iterations: 0
distill_envs: 256           # aircraft flown together while collecting
bc_steps: 1000              # steps of ppc-ftc flying them (the residual 0): 256 000 labels
dagger_steps: 1000          # steps per DAgger round: 256 000 oracle labels each
dagger_beta: 0.5            # first round: half the episodes flown by the oracle, down to 0
fit_steps: 400              # Adam steps per fit, over all labels so far
fit_batch_size: 1024
fit_learning_rate: 1.0e-3
# -- PPO (ppo-residual's settings, with the exploration noise scaled to the authority)
n_envs: 32
n_timesteps: 1000000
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
  log_std_init: -4.0        # sigma 0.018 x scale 2 = 0.037 of the travel (level 0's file: -2.9)
  ortho_init: true          # (SB3 initialises the action layer with gain 0.01: it starts as ppc-ftc)
