"""Learned policies: SB3 PPO from scratch and as a residual on the reference policy."""

from .policy import MODELS_DIR, LearnedPolicy, ResidualLearnedPolicy, load_learned, model_dir, shipped_seeds

PPOPolicy = LearnedPolicy
"""Registry entry ``ppo``."""
PPOResidualPolicy = ResidualLearnedPolicy
"""Registry entry ``ppo-residual``."""

__all__ = ["MODELS_DIR", "LearnedPolicy", "PPOPolicy", "PPOResidualPolicy", "ResidualLearnedPolicy", "load_learned",
           "model_dir", "shipped_seeds"]  # fmt: skip
