"""LQR with integral action on the pitch error, designed on the nominal linearisation at trim.

Design model (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed.,
§9.5 (discrete LQR) and §8.4 (integral control); Stevens, Lewis & Johnson, *Aircraft Control
and Simulation*, 3rd ed., §5.7 (LQR tracker with integral action)):

* ``otter_gym.dynamics.linearize(θ*, nominal)`` at the trim θ* of the design point (default:
  the nominal trim at α = 2°, θ* = −0.54°, V = 77.5 m/s, δ = −1.37° — the paper's operating
  point), x = [V, α, θ, q], both segments commanded together (``b = B·[1, 1]``);
* exact zero-order-hold discretisation at the env's dt (0.01 s; matrix exponential);
* augmented with the discrete integral of the pitch error, ξ_{k+1} = ξ_k + dt·e_k:

      x_a = [V − V*(θr), α − α*(θr), e = θ − θr, q − θ̇r, ξ]

  where (V*, α*, δ*)(θr) is the *nominal* trim at the current reference (tabulated,
  :class:`baselines._common.TrimTable`): the deviations are taken about the trim the
  reference asks for, which is the point the linear model describes when θr sits there;
* discrete algebraic Riccati equation solved by :func:`scipy.linalg.solve_discrete_are`
  (cost Σ x_aᵀ Q x_a + δᵀ R δ), gain ``K = (R + BᵀPB)⁻¹ BᵀPA``.

Weights: Bryson's rule (Bryson & Ho, *Applied Optimal Control*, 1975, §5.4;
Q_ii = 1 / (largest acceptable deviation)², R = 1 / (largest acceptable deflection)²), with
the acceptable deviations as keyword arguments (defaults are the tuned values):

    ΔV 10 m/s, Δα 4°, e 1°, q − θ̇r 1°/s, ξ 0.5°·s, δ 5°.

The ratios were picked by a grid search on the nonlinear benchmark (e ∈ 0.5…2°,
q ∈ 0.5…8°/s, ξ ∈ 0.25…2°·s, Δα ∈ {4°, 90°}; 100 episodes each of nominal/loe/stuck/compound
on the tuning seeds 100000…100099, disjoint from the benchmark's test seeds 1 000 000 + k and up).  The heavy
rate weight matters most: with q − θ̇r at 8°/s (K_q ≈ 1.2) large initial errors drive the
rate-limited elevator into a pitch oscillation (success on nominal 0.22); at 1°/s the
result sits on a plateau with the neighbouring weights.  ΔV and Δα weights barely matter
(K_V ≈ 1e-4).  Resulting gain at the design point (δ = −K x_a, SI)::

    K = [−1.0e−4 rad/(m/s), 0.556, −8.94, −3.76 s, −7.77 1/s]

Closed-loop discrete poles as s = ln z / dt: design model −51.8, −1.62, −1.11 ± 0.85j
(ζ 0.79), −0.052 (speed mode); with the 20 ms servo added: −20.1 ± 39.5j (ζ 0.45),
−1.61, −1.11 ± 0.86j, −0.052.  Loop broken at the elevator command, servo included:
gain margin 15.1 dB (checked: unstable between ×5.5 and ×6 gain), phase margin 50° at a
33 rad/s crossover (the servo lag, which the design model omits, and the 40°/s rate limit
are what limit this design; LQR's return-difference margins hold only for the design model).

Control law::

    δc = δ*(θr) + θ̈r / (b V²) − K x_a,   δ = clip(δc, travel)        (both segments)

``θ̈r/(bV²)`` (optional, ``accel_feedforward``) is the nominal pitch-acceleration inversion
with b = ρScCm4/(2Iy) < 0.  Anti-windup: back-calculation on ξ against the travel,
ξ̇ = e − (δ − δc)/(K_ξ·Tt) (Åström & Hägglund, *Advanced PID Control*, 2006, §3.5),
and conditional integration (ξ frozen while |e| ≥ ``integral_zone_deg``), exactly as in
:class:`baselines.pid.PID`.

Gain scheduling (``schedule=True``, default False): the design is repeated at the nominal
trims θ* ∈ [−5°, 9°] (1° grid) and K is interpolated linearly in θr.  With ``schedule=False``
the single design-point gain is used everywhere.

Assumptions: V, α, θ, q measured (possibly noisy), θr, θ̇r, θ̈r exact; nominal model only —
the policy never knows the faults or the episode's true trim (the integrator absorbs the
mismatch).  The servo lag (20 ms) is *not* in the design model; ``design_report()``
checks the closed loop with it (and with the design model alone).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from otter_gym.observation import ObsIndex

from ._common import DEG, TrimIntegralPolicy, check_bool, check_number, theta_at_alpha
from ._linear import discrete_margins, elevator_model, with_servo, zoh

__all__ = ["LQR", "lqr_design"]

#: trims (θ*, deg) of the gain schedule
SCHEDULE_GRID_DEG = np.arange(-5.0, 9.0 + 1e-9, 1.0)


def lqr_design(theta_design: float, params, dt: float, Q: NDArray, R: NDArray) -> dict:
    """Discrete LQR with integral action at the nominal trim θ* = ``theta_design`` [rad].

    Returns ``Ad (5,5)``, ``Bd (5,1)`` (augmented, ZOH), ``P`` (DARE solution), ``K (1,5)``,
    the closed-loop matrix ``Acl = Ad − Bd K`` and the design trim ``x_trim``, ``u_trim``.
    """
    A, b, x_trim, u_trim = elevator_model(theta_design, params)
    Ad4, Bd4 = zoh(A, b.reshape(-1, 1), dt)
    Ad = np.zeros((5, 5))
    Ad[:4, :4] = Ad4
    Ad[4, 2] = dt  # ξ_{k+1} = ξ_k + dt·e_k (e is the θ deviation)
    Ad[4, 4] = 1.0
    Bd = np.zeros((5, 1))
    Bd[:4] = Bd4
    P = solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    return {"A": A, "b": b, "Ad": Ad, "Bd": Bd, "P": P, "K": K, "Acl": Ad - Bd @ K, "Q": Q, "R": R,
            "x_trim": x_trim, "u_trim": u_trim}  # fmt: skip


class LQR(TrimIntegralPolicy):
    """Discrete LQR (ZOH model at trim) with integral action, trim feedforward and anti-windup.

    Parameters (all keyword; acceptable deviations of Bryson's rule)
    ----------
    env : otter_gym env (single or vector, possibly wrapped)
    max_dV_mps : float, default 10.0, in (0, 100]
    max_dalpha_deg : float, default 4.0, in (0, 90]
    max_error_deg : float, default 1.0, in (0, 90]
    max_rate_deg_s : float, default 1.0, in (0, 500]
    max_integral_deg_s : float, default 0.5, in (0, 1000]
    max_deflection_deg : float, default 5.0, in (0, 90]
    design_alpha_deg : float, default 2.0, inside the nominal trim range
        Trim angle of attack of the (unscheduled) design point.
    schedule : bool, default False
        Interpolate K over nominal trims θ* ∈ [−5°, 9°] by θr.
    accel_feedforward : bool, default True
    tracking_time_s : float, default 0.5, in (0, 100]   (back-calculation Tt)
    integral_zone_deg : float, default 3.0, in (0, 90]
    """

    def __init__(
        self,
        env: Any,
        max_dV_mps: float = 10.0,
        max_dalpha_deg: float = 4.0,
        max_error_deg: float = 1.0,
        max_rate_deg_s: float = 1.0,
        max_integral_deg_s: float = 0.5,
        max_deflection_deg: float = 5.0,
        design_alpha_deg: float = 2.0,
        schedule: bool = False,
        accel_feedforward: bool = True,
        tracking_time_s: float = 0.5,
        integral_zone_deg: float = 3.0,
    ):
        super().__init__(env)
        dev = [
            check_number("max_dV_mps", max_dV_mps, 0.0, 100.0, low_open=True),
            check_number("max_dalpha_deg", max_dalpha_deg, 0.0, 90.0, low_open=True) * DEG,
            check_number("max_error_deg", max_error_deg, 0.0, 90.0, low_open=True) * DEG,
            check_number("max_rate_deg_s", max_rate_deg_s, 0.0, 500.0, low_open=True) * DEG,
            check_number("max_integral_deg_s", max_integral_deg_s, 0.0, 1000.0, low_open=True) * DEG,
        ]
        umax = check_number("max_deflection_deg", max_deflection_deg, 0.0, 90.0, low_open=True) * DEG
        self.Q = np.diag(1.0 / np.square(dev))
        self.R = np.array([[1.0 / umax**2]])
        self.schedule = check_bool("schedule", schedule)
        self._init_feedforward(
            check_bool("accel_feedforward", accel_feedforward),
            check_number("tracking_time_s", tracking_time_s, 0.0, 100.0, low_open=True),
            check_number("integral_zone_deg", integral_zone_deg, 0.0, 90.0, low_open=True) * DEG,
        )
        p = self.plant.params
        self.design_alpha = check_number("design_alpha_deg", design_alpha_deg, -10.0, 15.0) * DEG
        self.design_theta = theta_at_alpha(self.design_alpha, p)
        self.design = lqr_design(self.design_theta, p, self.plant.dt, self.Q, self.R)
        self.K = self.design["K"][0].copy()
        if self.schedule:
            gains = [lqr_design(th * DEG, p, self.plant.dt, self.Q, self.R)["K"][0] for th in SCHEDULE_GRID_DEG]
            self._sched_th = SCHEDULE_GRID_DEG * DEG
            self._sched_K = np.array(gains)  # (n_grid, 5)

    def gains(self, theta_ref: NDArray[np.float64]) -> NDArray[np.float64]:
        """``K`` per entry, shape (N, 5): the design-point gain, or the schedule at θr."""
        th = np.asarray(theta_ref, dtype=np.float64)
        if not self.schedule:
            return np.broadcast_to(self.K, (*th.shape, 5))
        return np.stack([np.interp(th, self._sched_th, self._sched_K[:, j]) for j in range(5)], axis=-1)

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        V = obs[:, ObsIndex.V]
        theta_r = obs[:, ObsIndex.THETA_REF]
        ff, Vt, at = self._feedforward(obs)
        e = obs[:, ObsIndex.THETA] - theta_r
        x = np.stack([V - Vt, obs[:, ObsIndex.ALPHA] - at, e, obs[:, ObsIndex.Q] - obs[:, ObsIndex.THETA_REF_DOT],
                      self._xi], axis=-1)  # fmt: skip
        K = self.gains(theta_r)
        # u = ff − K x: the integral gain of ξ is −K[:, 4]
        return self._saturate_and_integrate(ff - np.einsum("nj,nj->n", K, x), e, -K[:, 4])

    # -- design documentation ----------------------------------------------------------------
    def design_report(self) -> dict:
        """Closed-loop discrete poles of the design model (and with the 20 ms servo added).

        Returns ``K``, ``z_poles`` (eig of Ad − Bd K), ``s_poles`` (ln z / dt),
        ``z_poles_servo`` (the same gain on the model with the servo lag, u = −K x applied
        through the lag), ``gain_margin_db`` / ``phase_margin_deg`` / ``crossover_rad_s`` (loop
        broken at the elevator command, servo included), ``dare_residual`` (max |AᵀPA − P − AᵀPB(R+BᵀPB)⁻¹BᵀPA + Q|) and
        ``stable`` / ``stable_servo``.
        """
        d = self.design
        dt = self.plant.dt
        z = np.linalg.eigvals(d["Acl"])
        Ad, Bd, P, Q, R = d["Ad"], d["Bd"], d["P"], d["Q"], d["R"]
        res = Ad.T @ P @ Ad - P - Ad.T @ P @ Bd @ np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad) + Q
        # with the servo: 5-state plant (x, δ_applied), ZOH, plus ξ
        As, bs = with_servo(d["A"], d["b"], self.plant.actuator.servo_time_constant_s)
        Ads, Bds = zoh(As, bs, dt)
        ns = Ads.shape[0]
        M = np.zeros((ns + 1, ns + 1))
        M[:ns, :ns] = Ads
        M[ns, 2] = dt
        M[ns, ns] = 1.0
        Bm = np.zeros((ns + 1, 1))
        Bm[:ns] = Bds
        Km = np.zeros((1, ns + 1))
        Km[0, :4] = self.K[:4]
        Km[0, ns] = self.K[4]
        zs = np.linalg.eigvals(M - Bm @ Km)
        # loop broken at the elevator command (with the servo): L(z) = K_x G(z) + K_ξ dt/(z−1) G_θ(z)
        I = np.eye(ns)
        kx = np.zeros(ns)
        kx[:4] = self.K[:4]

        def loop(zz: complex) -> complex:
            G = np.linalg.solve(zz * I - Ads, Bds[:, 0])
            return kx @ G + self.K[4] * dt / (zz - 1.0) * G[2]

        margins = discrete_margins(loop, dt)
        return {**margins, "design_theta_deg": self.design_theta / DEG, "K": self.K.copy(), "z_poles": z,
                "s_poles": np.log(z.astype(complex)) / dt, "z_poles_servo": zs,
                "s_poles_servo": np.log(zs.astype(complex)) / dt,
                "dare_residual": float(np.abs(res).max()), "dare_scale": float(np.abs(P).max()),
                "stable": bool(np.all(np.abs(z) < 1.0)), "stable_servo": bool(np.all(np.abs(zs) < 1.0))}  # fmt: skip
