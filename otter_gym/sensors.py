"""The sensors' datasheet: what the measurements of V, α, θ, q are worth.

One home for the noise figures: the env draws its sensor noise with them
(:mod:`otter_gym.disturbances`), and a controller may know them as a designer reads a datasheet
(:attr:`otter_gym.dynamics.PlantKnowledge.sensor_noise_std`), never from the module that draws the
disturbances and faults.
"""

from __future__ import annotations

from .units import DEG

__all__ = ["SENSOR_NOISE_STD"]

SENSOR_NOISE_STD: tuple[float, float, float, float] = (0.3, 0.1 * DEG, 0.05 * DEG, 0.1 * DEG)
"""σ of the white measurement noise on [V m/s, α rad, θ rad, q rad/s] (an air-data computer and a MEMS AHRS)."""
