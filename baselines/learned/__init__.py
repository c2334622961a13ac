"""Learned policies: SB3 PPO from scratch and as a residual on the reference policy; RecurrentPPO; rl-ftc; SAC."""

from .policy import (
    LEARNED_ALGOS,
    MODELS_DIR,
    POLICY_FILES,
    LearnedPolicy,
    RecurrentLearnedPolicy,
    ResidualLearnedPolicy,
    RLFTCPolicy,
    SACLearnedPolicy,
    export_run,
    load_learned,
    model_class,
    model_dir,
    save_policy,
    shipped_seeds,
)

PPOPolicy = LearnedPolicy
"""Registry entry ``ppo``."""
PPOResidualPolicy = ResidualLearnedPolicy
"""Registry entry ``ppo-residual``."""
RecurrentPPOPolicy = RecurrentLearnedPolicy
"""Registry entry ``recurrent-ppo``."""

__all__ = ["LEARNED_ALGOS", "MODELS_DIR", "POLICY_FILES", "LearnedPolicy", "PPOPolicy", "PPOResidualPolicy",
           "RLFTCPolicy", "RecurrentLearnedPolicy", "RecurrentPPOPolicy", "ResidualLearnedPolicy", "SACLearnedPolicy",
           "export_run",
           "load_learned", "model_class", "model_dir", "save_policy", "shipped_seeds"]  # fmt: skip
