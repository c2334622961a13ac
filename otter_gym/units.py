"""Units: SI and radians inside the package; degrees only at the edges, through these."""

from __future__ import annotations

import math

__all__ = ["DEG", "FT", "FT_LBF", "G0", "HP", "INCH", "KT", "LBF", "LBM", "PSF", "SLUG", "SLUG_FT2"]

DEG = math.pi / 180.0
"""One degree in radians: ``angle_rad = angle_deg * DEG``, ``angle_deg = angle_rad / DEG``."""

# Imperial units, for reading JSBSim's aircraft definitions (otter_gym.sixdof): exact by definition
FT = 0.3048
"""One foot in metres."""
INCH = 0.0254
"""One inch in metres."""
LBM = 0.45359237
"""One pound (mass) in kilograms."""
G0 = 9.80665
"""Standard gravity [m/s²] (the pound-force's, the standard atmosphere's, the whole aircraft's flat Earth's)."""
LBF = LBM * G0
"""One pound-force in newtons (the pound under standard gravity)."""
SLUG = LBF / FT
"""One slug in kilograms (the mass one pound-force accelerates at 1 ft/s²)."""
SLUG_FT2 = SLUG * FT * FT
"""One slug·ft² in kg·m²."""
FT_LBF = FT * LBF
"""One foot-pound-force (a torque) in N·m."""
HP = 550.0 * FT_LBF
"""One (mechanical) horsepower, 550 ft·lbf/s, in watts."""
PSF = LBF / (FT * FT)
"""One pound-force per square foot in pascals."""
KT = 1852.0 / 3600.0
"""One knot in m/s."""
