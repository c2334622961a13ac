"""Learned policies: SB3 PPO from scratch and as a residual on the reference policy."""

from .policy import MODELS_DIR, LearnedPolicy, ResidualLearnedPolicy, load_learned, model_dir

__all__ = ["MODELS_DIR", "LearnedPolicy", "ResidualLearnedPolicy", "load_learned", "model_dir"]
