"""``rl-ftc``'s optional first phase: learn from the privileged oracle (DAgger) before PPO.

``otter-gym train --algo rl-ftc`` runs :func:`distill` on the PPO policy it is about to train
(``experiments/train.py``) when ``dagger_iterations`` > 0, then PPO trains it on the env's
reward.  The shipped seeds skip it (``dagger_iterations: 0``): measured, a student taught by the
oracle flies fewer episodes than the reference it corrects (docs/CONTROLLER.md §7.8).  Read top
to bottom:

1. **The student** is ``rl-ftc``'s PPO actor: a residual ``r`` on ``ppc-ftc``'s action, the env
   applying ``clip(a_ref + scale·r, −1, 1)`` (:class:`otter_gym.wrappers.ResidualPolicyVectorWrapper`),
   on what every controller sees: the observation, ``a_ref``, the envelope margin and their
   command–response history (:class:`otter_gym.wrappers.CommandHistoryVector`, ``history_steps``),
   normalised like ``VecNormalize`` with statistics of the first data set.
2. **The reference, cloned**: ``ppc-ftc`` flies ``bc_steps`` steps of the training mix in a batch
   of ``distill_envs`` aircraft, and the student regresses the residual 0 on them (MSE on the
   action mean): it starts as the reference.
3. **DAgger with the oracle as teacher**: for ``dagger_iterations`` rounds the batch is flown
   by the student, or, per episode with probability β (from ``dagger_beta`` down to 0), by the
   oracle; every visited state is labelled with the residual that gives the privileged oracle's
   action, ``clip((a_oracle − a_ref)/scale, −1, 1)`` (the oracle reads the true faults through
   the env's privileged interface, ``baselines/oracle.py``; the student never does), the labels
   are added to the data set and the student regresses all of it.

Nothing here runs at evaluation time: the shipped policy is the student alone.
"""

from __future__ import annotations

import time

import numpy as np

from otter_gym.observation import N_OBS

DISTILL_SEED = 30_000_000
"""Seeds of the distillation's aircraft: ``DISTILL_SEED + 1000·K + i`` for training seed K (a block
of their own, disjoint from tuning, validation and test episodes; docs/seeds.md)."""
DISTILL_KEYS = ("history_steps", "distill_envs", "bc_steps", "dagger_iterations", "dagger_steps", "dagger_beta",
                "fit_steps", "fit_batch_size", "fit_learning_rate")  # fmt: skip
"""Hyperparameters of the distillation phases (``baselines/configs/rl-ftc.yaml``)."""


def _rollout(env, x, student, labeller, steps: int, beta: float, rng: np.random.Generator):
    """``steps`` steps of ``env`` (the residual wrapper, under a CommandHistoryVector if the student
    has a history) from its current features ``x``.

    Every visited state is labelled with ``labeller(features)``; a row is flown by the labeller
    when its episode drew it (probability ``beta`` at every episode start; ``beta = 1``: always)
    and by ``student(features)`` otherwise.  Returns the features, the labels and the features
    the env is left at.
    """
    n = env.num_envs
    feats, labels = [], []
    by_teacher = rng.uniform(size=n) < beta
    for _ in range(steps):
        label = labeller(x)
        feats.append(x)
        labels.append(label)
        action = label if by_teacher.all() else np.where(by_teacher[:, None], label, student(x))
        x, _, term, trunc, _ = env.step(action)
        done = term | trunc
        if done.any():
            by_teacher[done] = rng.uniform(size=int(done.sum())) < beta
    return np.concatenate(feats), np.concatenate(labels).astype(np.float32), x


def _fit(policy, norm, X: np.ndarray, Y: np.ndarray, hp: dict, rng: np.random.Generator) -> float:
    """``fit_steps`` Adam steps of MSE between the student's action mean and the labels."""
    import torch

    opt = torch.optim.Adam([p for n, p in policy.named_parameters() if not n.startswith(("value_net",))],
                           lr=hp["fit_learning_rate"])  # fmt: skip
    Xn = torch.as_tensor(norm(X))
    Yt = torch.as_tensor(Y)
    loss = torch.tensor(0.0)
    for _ in range(hp["fit_steps"]):
        idx = torch.as_tensor(rng.integers(0, len(Xn), size=hp["fit_batch_size"]))
        latent = policy.mlp_extractor.forward_actor(policy.extract_features(Xn[idx]))
        loss = torch.mean((policy.action_net(latent) - Yt[idx]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss.detach())


def distill(policy, hp: dict, seed: int, log=print, level: int = 0):
    """Start ``policy`` (an SB3 ``ActorCriticPolicy`` on the residual's history features) as
    ``ppc-ftc``, then DAgger from the oracle on level ``level``'s episodes; returns the observation
    normalisation it was trained with (a ``VecNormalize``-style normaliser,
    :class:`baselines.learned.policy._Normalizer`)."""
    import torch

    import baselines
    from baselines.learned.policy import _Normalizer
    from otter_gym.envs import TwinOtterPitchVectorEnv
    from otter_gym.policies import PPCFTC
    from otter_gym.wrappers import CommandHistoryVector, ResidualPolicyVectorWrapper

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    plant = TwinOtterPitchVectorEnv(hp["distill_envs"], scenario=hp["scenario"], **({"level": level} if level else {}))
    scale = hp["residual_scale"]
    env = ResidualPolicyVectorWrapper(plant, PPCFTC(plant), scale=scale)
    if hp["history_steps"]:
        env = CommandHistoryVector(env, steps=hp["history_steps"])
    x, _ = env.reset(seed=DISTILL_SEED + 1000 * seed)
    oracle = baselines.make("oracle", plant)  # reads the env's privileged interface

    def no_correction(features):
        return np.zeros((len(features), 2))

    def oracle_residual(features):  # the reference's action follows the observation in the features
        obs, ref = features[:, :N_OBS].astype(np.float64), features[:, N_OBS:N_OBS + 2].astype(np.float64)
        return np.clip((oracle.predict(obs)[0].astype(np.float64) - ref) / scale, -1.0, 1.0)

    t0 = time.perf_counter()
    X, Y, x = _rollout(env, x, None, no_correction, hp["bc_steps"], 1.0, rng)
    norm = _Normalizer(X.mean(axis=0).astype(np.float64), X.var(axis=0).astype(np.float64) + 1e-12)
    loss = _fit(policy, norm, X, Y, hp, rng)
    log(f"distill: the reference (residual 0) on {len(X)} steps, MSE {loss:.2e} ({time.perf_counter() - t0:.0f} s)")

    def student(features):
        with torch.no_grad():
            latent = policy.mlp_extractor.forward_actor(policy.extract_features(torch.as_tensor(norm(features))))
            return np.clip(policy.action_net(latent).numpy().astype(np.float64), -1.0, 1.0)

    Xs, Ys = [], []  # DAgger's data set: the oracle's labels only (the reference's were a warm start)
    rounds = hp["dagger_iterations"]
    for k in range(rounds):
        beta = hp["dagger_beta"] * (1.0 - k / max(rounds - 1, 1))
        Xk, Yk, x = _rollout(env, x, student, oracle_residual, hp["dagger_steps"], beta, rng)
        Xs.append(Xk)
        Ys.append(Yk)
        loss = _fit(policy, norm, np.concatenate(Xs), np.concatenate(Ys), hp, rng)
        log(f"distill: DAgger {k + 1}/{rounds} (beta {beta:.2f}), {sum(len(a) for a in Xs)} oracle labels, "
            f"MSE {loss:.2e} ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    env.close()
    return norm
