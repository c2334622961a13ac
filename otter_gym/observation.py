"""The observation layout, shared by the envs (which write it) and the policies (which read it).

It lives below both so that a controller can decode observations without importing the
environment (and so without any route to the true fault).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["N_OBS", "OBSERVATION_NAMES", "OBS_HIGH", "OBS_LOW", "ObsIndex"]

OBSERVATION_NAMES: tuple[str, ...] = (
    "airspeed_mps",
    "alpha_rad",
    "theta_rad",
    "pitch_rate_rad_s",
    "theta_ref_rad",
    "theta_ref_rate_rad_s",
    "theta_ref_accel_rad_s2",
    "tracking_error_rad",
    "bound_lower_rad",
    "bound_upper_rad",
    "time_s",
    "last_action_segment1",
    "last_action_segment2",
)
"""Names of the observation entries, in order (measured signals carry sensor noise)."""

N_OBS = len(OBSERVATION_NAMES)

OBS_LOW = np.array([0, -math.pi / 2, -math.pi, -20, -math.pi / 2, -10, -100, -2 * math.pi, -math.pi, 0, 0, -1, -1],
                   dtype=np.float32)  # fmt: skip
OBS_HIGH = np.array([200, math.pi / 2, math.pi, 20, math.pi / 2, 10, 100, 2 * math.pi, 0, math.pi, 1e4, 1, 1],
                    dtype=np.float32)  # fmt: skip


class ObsIndex:
    """Column of each observation entry (``obs[..., ObsIndex.THETA]``)."""

    V = 0
    ALPHA = 1
    THETA = 2
    Q = 3
    THETA_REF = 4
    THETA_REF_DOT = 5
    THETA_REF_DDOT = 6
    ERROR = 7
    BOUND_LOWER = 8
    BOUND_UPPER = 9
    TIME = 10
    LAST_ACTION_1 = 11
    LAST_ACTION_2 = 12
