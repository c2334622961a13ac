"""The whole aircraft: a six-degree-of-freedom DHC-6 Twin Otter built on JSBSim's definition (issue 30).

:func:`load_dhc6` reads the definition; :mod:`otter_gym.sixdof.aerodynamics` evaluates its forces and
moments; :mod:`otter_gym.sixdof.atmosphere` is the standard atmosphere they are checked in
(docs/MODEL.md "The whole aircraft").
"""

from .definition import DHC6Definition, load_dhc6

__all__ = ["DHC6Definition", "load_dhc6"]
