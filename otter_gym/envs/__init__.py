"""The Gymnasium environments: the single env, the native vector env and rendering."""

from .pitch_env import TwinOtterPitchEnv
from .vector_env import TwinOtterPitchVectorEnv

__all__ = ["TwinOtterPitchEnv", "TwinOtterPitchVectorEnv"]
