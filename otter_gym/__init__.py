"""otter_gym: a fault-tolerant pitch-tracking benchmark on the Twin Otter.

``import otter_gym`` registers ``otter_gym/TwinOtterPitch-v0`` with Gymnasium (single env and native
vector env) and one id per level, ``otter_gym/TwinOtterPitch-L0-v0`` … ``-L2-v0``
(:mod:`otter_gym.levels`; ``TwinOtterPitch-v0`` is level 0, and ``level=`` on ``gym.make`` or
``gym.make_vec`` picks any level).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "otter_gym/TwinOtterPitch-v0"
LEVEL_ENV_IDS = {level: f"otter_gym/TwinOtterPitch-L{level}-v0" for level in (0, 1, 2)}
"""The registered id of each level (Safety-Gymnasium's style: the level in the id)."""

for _id, _kwargs in ((ENV_ID, {}), *((i, {"level": level}) for level, i in LEVEL_ENV_IDS.items())):
    if _id not in registry:
        register(
            id=_id,
            entry_point="otter_gym.envs.pitch_env:TwinOtterPitchEnv",
            vector_entry_point="otter_gym.envs.vector_env:TwinOtterPitchVectorEnv",
            kwargs=_kwargs,
        )

SIXDOF_ENV_ID = "otter_gym/TwinOtter-v0"
"""The whole aircraft (:mod:`otter_gym.envs.sixdof_env`; needs ``jsbsim``, the ``sixdof`` extra)."""
if SIXDOF_ENV_ID not in registry:
    register(id=SIXDOF_ENV_ID, entry_point="otter_gym.envs.sixdof_env:TwinOtterEnv",
             vector_entry_point="otter_gym.envs.sixdof_env:TwinOtterVectorEnv")  # fmt: skip

__all__ = ["ENV_ID", "LEVEL_ENV_IDS", "SIXDOF_ENV_ID", "__version__"]
