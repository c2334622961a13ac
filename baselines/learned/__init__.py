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
    env_level,
    export_run,
    load_learned,
    load_sb3_state,
    model_class,
    model_dir,
    model_level,
    read_policy_spec,
    read_sb3_zip,
    read_vecnormalize,
    restore_vecnormalize,
    save_policy,
    shipped_levels,
    shipped_seeds,
    unpickle_vecnormalize,
    vecnormalize_stats,
    write_vecnormalize,
)

PPOPolicy = LearnedPolicy
"""Registry entry ``ppo``."""
PPOResidualPolicy = ResidualLearnedPolicy
"""Registry entry ``ppo-residual``."""
RecurrentPPOPolicy = RecurrentLearnedPolicy
"""Registry entry ``recurrent-ppo``."""

__all__ = ["LEARNED_ALGOS", "MODELS_DIR", "POLICY_FILES", "LearnedPolicy", "PPOPolicy", "PPOResidualPolicy",
           "RLFTCPolicy", "RecurrentLearnedPolicy", "RecurrentPPOPolicy", "ResidualLearnedPolicy", "SACLearnedPolicy",
           "env_level", "export_run", "load_learned", "load_sb3_state", "model_class", "model_dir", "model_level",
           "read_policy_spec", "read_sb3_zip", "read_vecnormalize", "restore_vecnormalize", "save_policy",
           "shipped_levels", "shipped_seeds",
           "unpickle_vecnormalize", "vecnormalize_stats", "write_vecnormalize"]  # fmt: skip
