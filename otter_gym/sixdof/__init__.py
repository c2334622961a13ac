"""The whole aircraft: a six-degree-of-freedom DHC-6 Twin Otter built on JSBSim's definition (issue 30).

:func:`load_dhc6` reads the definition; :mod:`otter_gym.sixdof.aerodynamics` evaluates its forces and
moments, :mod:`otter_gym.sixdof.propulsion` its engines and propellers, :mod:`otter_gym.sixdof.rigid_body`
its equations of motion, in :mod:`otter_gym.sixdof.atmosphere`'s standard atmosphere (docs/MODEL.md §13,
"The whole aircraft"); :mod:`otter_gym.sixdof.batch` flies N of them, and ``otter_gym/TwinOtter-v0``
(:mod:`otter_gym.envs.sixdof_env`) is the env on top.
"""

from .definition import DHC6Definition, load_dhc6

__all__ = ["DHC6Definition", "load_dhc6"]
