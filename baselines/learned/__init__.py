"""Learned policies: SB3 PPO from scratch and as a residual on the reference policy."""

from .policy import (
    MODELS_DIR,
    POLICY_FILES,
    LearnedPolicy,
    ResidualLearnedPolicy,
    export_run,
    load_learned,
    model_dir,
    save_policy,
    shipped_seeds,
)

PPOPolicy = LearnedPolicy
"""Registry entry ``ppo``."""
PPOResidualPolicy = ResidualLearnedPolicy
"""Registry entry ``ppo-residual``."""

__all__ = ["MODELS_DIR", "POLICY_FILES", "LearnedPolicy", "PPOPolicy", "PPOResidualPolicy", "ResidualLearnedPolicy",
           "export_run", "load_learned", "model_dir", "save_policy", "shipped_seeds"]  # fmt: skip
