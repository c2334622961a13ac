"""otter_gym: a fault-tolerant pitch-tracking benchmark on the Twin Otter.

``import otter_gym`` registers ``otter_gym/TwinOtterPitch-v0`` with Gymnasium (single env
and native vector env).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "otter_gym/TwinOtterPitch-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="otter_gym.envs.pitch_env:TwinOtterPitchEnv",
        vector_entry_point="otter_gym.envs.vector_env:TwinOtterPitchVectorEnv",
    )

__all__ = ["ENV_ID", "__version__"]
