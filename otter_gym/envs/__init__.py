"""The Gymnasium environments: the single env, the native vector env and rendering.

Both envs give numeric infos (one schema, docs/API.md "Info"); :func:`loss_reason` and
:func:`fault_dicts` turn a loss-of-control code and packed fault rows back into the readable forms.
"""

from .common import fault_dicts, loss_reason
from .pitch_env import TwinOtterPitchEnv
from .vector_env import FAULT_COLUMNS, LOSS_REASONS, TwinOtterPitchVectorEnv

__all__ = ["FAULT_COLUMNS", "LOSS_REASONS", "TwinOtterPitchEnv", "TwinOtterPitchVectorEnv", "fault_dicts",
           "loss_reason"]  # fmt: skip
