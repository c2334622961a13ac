"""Analytical policies shipped with the environment; the reference policy is :class:`PPCFTC`."""

from .base import PlantKnowledge, Policy

__all__ = ["PlantKnowledge", "Policy"]
