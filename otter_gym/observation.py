"""The observation layout, shared by the envs (which write it) and the policies (which read it).

It lives below both so that a controller can decode observations without importing the
environment (and so without any route to the true fault).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_TIME_S", "N_OBS", "OBSERVATION_NAMES", "OBS_HIGH", "OBS_LOW", "ObsIndex", "check_observation"]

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

MAX_TIME_S = 1e4
"""Upper bound of the observation's time column: no episode may be longer (``max_duration_s``)."""

OBS_LOW = np.array([0, -math.pi / 2, -math.pi, -20, -math.pi / 2, -10, -100, -2 * math.pi, -math.pi, 0, 0, -1, -1],
                   dtype=np.float32)  # fmt: skip
OBS_HIGH = np.array([200, math.pi / 2, math.pi, 20, math.pi / 2, 10, 100, 2 * math.pi, 0, math.pi, MAX_TIME_S, 1, 1],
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


_LOW64 = OBS_LOW.astype(np.float64)
_HIGH64 = OBS_HIGH.astype(np.float64)


def check_observation(observation) -> np.ndarray:
    """One observation ``(13,)`` or a batch ``(N, 13)`` as a float64 batch ``(N, 13)``.

    Raises ``ValueError`` naming the problem for a wrong shape, a non-numeric or non-finite
    entry, or an entry outside the observation space (the env clips every observation into
    it, so anything outside did not come from the env and would drive a controller to NaN).
    Numbers only: strings (even ``"1.5"``, which NumPy would convert), booleans and object arrays are
    refused, as ``env.step`` refuses them as actions.  An empty batch ``(0, 13)`` is returned as it is.
    """
    expected = f"a float array of shape ({N_OBS},) or (n, {N_OBS})"
    try:  # (no dtype here: asarray(..., dtype=float) would read numeric strings as numbers)
        raw = np.asarray(observation) if not isinstance(observation, (str, bytes, dict, set)) else None
    except (TypeError, ValueError):  # ragged nesting
        raw = None
    if raw is None or raw.dtype.kind not in "iuf":
        got = f"dtype {raw.dtype}, shape {raw.shape}" if raw is not None else type(observation).__name__
        raise ValueError(f"observation must be numeric, {expected}; got {got}: {observation!r:.80}")
    obs = raw.astype(np.float64, copy=False)
    if obs.ndim not in (1, 2) or obs.shape[-1:] != (N_OBS,):
        raise ValueError(f"observation must have shape ({N_OBS},) or (N, {N_OBS}), got {obs.shape}")
    obs = obs.reshape(-1, N_OBS)
    if not np.isfinite(obs).all():
        raise ValueError("observation contains non-finite values")
    bad = (obs < _LOW64) | (obs > _HIGH64)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise ValueError(
            f"observation entry {OBSERVATION_NAMES[col]!r} = {obs[row, col]:g} (row {row}) is outside the "
            f"observation space [{_LOW64[col]:g}, {_HIGH64[col]:g}]"
        )
    return obs
