"""Units: SI and radians inside the package; degrees only at the edges, through these."""

from __future__ import annotations

import math

__all__ = ["DEG"]

DEG = math.pi / 180.0
"""One degree in radians: ``angle_rad = angle_deg * DEG``, ``angle_deg = angle_rad / DEG``."""
