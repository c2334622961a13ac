"""Analytical policies shipped with the environment; the reference policy is :class:`PPCFTC`."""

from .base import PlantKnowledge, Policy
from .ppc_ftc import PPCFTC, PPCFTCConfig

__all__ = ["PPCFTC", "PPCFTCConfig", "PlantKnowledge", "Policy"]
