"""Classical PID pitch-attitude hold with anti-windup and nominal trim feedforward.

Control law (both elevator segments get the same command; SI, radians)::

    e   = θ − θr,        ė = q − θ̇r                   (q is measured: no differentiated noise)
    δc  = δ_trim(θr) + s(V)·( Kp e + Ki ξ + Kd ė )       (positive δ pitches the nose DOWN)
    δ   = sat(δc) = clip(δc, δ_min, δ_max)               (segment travel −26° / +14°)
    ξ_{k+1} = ξ_k + dt·( e_k + (δ_k − δc_k) / (Ki_eff·Tt) )   (back-calculation anti-windup)

* Sign: Cm4 < 0, so a positive (nose-up) error needs a positive (trailing-edge-down)
  deflection; with δ = +K e the loop gain is negative as the plant requires.
* Derivative: on the error rate ``q − θ̇r`` with the *measured* pitch rate (the rate gyro),
  i.e. PID "with the derivative from a sensor" (Stevens, Lewis & Johnson, *Aircraft Control
  and Simulation*, 3rd ed., §4.4 pitch-attitude hold; Åström & Hägglund, *Advanced PID
  Control*, 2006, §3.3).  No finite differences, so no amplified sensor noise.
* Anti-windup: back-calculation against the *travel* (Åström & Hägglund 2006, §3.5): when the
  command exceeds the travel, the integrator is bled at rate (δ − δc)/(Ki·Tt) with tracking
  time ``Tt = sqrt(Ti·Td)`` (their rule of thumb, Ti = Kp/Ki, Td = Kd/Kp).  The rate limit
  and the servo lag are not modelled in the anti-windup (they are transient, not a bound).
  Integration is also *conditional* on ``|e| < integral_zone`` (default 1.5°): during a large
  initial transient ξ is frozen (neither e nor the bleed act) and only the PD part works,
  which avoids the overshoot that a large initial error would otherwise wind into ξ.  The
  bleed is frozen with it: alone it would wind ξ against the proportional term and hold the
  loop at a standing error.
* Feedforward: ``δ_trim(θr)``, the nominal-model trim deflection at the *current reference*
  (:func:`otter_gym.dynamics.trim` with the nominal parameters, tabulated on a 0.05° grid);
  optionally (``accel_feedforward``) the nominal pitch-acceleration inversion
  ``θ̈r / (b V²)`` with b = ρScCm4/(2Iy) < 0.  The integrator absorbs the trim mismatch of
  faults, coefficient errors and icing, which the policy never sees.
* Scheduling (``schedule_airspeed``): the feedback term is multiplied by ``s(V) = (V0/V)²``
  (clipped to [0.5, 2]) so the loop gain ``∝ q̄·Cm4`` stays at its design value when the
  airspeed drifts (V0 = trim airspeed of the design point); measured V is used.

Design (``PID.design_report()`` recomputes all of this):
  design point: nominal trim at α = 2° (θ = −0.54°, V = 77.5 m/s, δ = −1.37°) — the paper's
  operating point (docs/MODEL.md trim table).  Plant: the 4-state linearisation
  (:func:`otter_gym.dynamics.linearize`, short period ωn 3.44 rad/s ζ 0.75, phugoid
  0.134 rad/s ζ 0.15) with both segment columns summed, plus the 20 ms first-order servo,
  ZOH-discretised at dt = 0.01 s; the PID is the discrete law above (forward-Euler integral).
  Gains: among gains meeting ≥ 6 dB / 45° on this linear model, the ones with the best
  success on the nonlinear benchmark, by a grid search (kp ∈ 2…12, kd/kp ∈ 0.1…0.5,
  ki ∈ 1…16; 100 episodes each of nominal/loe/stuck/compound on the *tuning* seeds
  100000…100099, disjoint from the benchmark's test seeds 1 000 000 + k and up).  Success rises with kp up to a
  plateau at kp ≈ 8–12 with Td = kd/kp ≈ 0.4 s.  Conditional integration matters more than
  any gain: on the tuning seeds, success nominal / compound is 0.51 / 0.24 without it,
  0.98 / 0.76 with a 3° zone and 0.98 / 0.84 with a 1–2° zone (1.5° chosen; it removes the
  overshoot past the narrow opposite-side bound after a 15° initial error):

      Kp = 10 rad/rad,  Ki = 16 rad/(rad·s),  Kd = 4 rad/(rad/s)    (Ti = 0.625 s, Td = 0.4 s)

  Resulting discrete closed-loop poles, as s = ln z / dt (``design_report()``):
  −19.6 ± 41.0j (pitch-rate loop with the servo, ζ 0.43), −1.16 ± 1.49j (ζ 0.61),
  −1.75, −0.051 (the speed mode, nearly unobservable in θ); gain margin 14.5 dB (phase
  crossover 97 rad/s; checked: the loop goes unstable between ×5.3 and ×5.6 gain),
  phase margin 47° at a 34 rad/s gain crossover.  These are small-signal figures: a 1°
  error step already asks for 10° of elevator, which the 40°/s rate limit needs 0.25 s to
  deliver, so beyond a fraction of a degree the response is rate- and travel-limited and
  the anti-windup and the integral zone carry it.

Assumptions: the observation's V, α, θ, q are the (possibly noisy) measurements; θr, θ̇r, θ̈r
are exact; the policy knows only the nominal model and the actuator travel, never the fault or
the episode's true trim.  The integrator state is kept per batch entry and reset to zero at
each episode start (``episode_start`` or ``time_s == 0``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from otter_gym.observation import ObsIndex

from ._common import DEG, TrimIntegralPolicy, check_bool, check_number, theta_at_alpha
from ._linear import discrete_margins, elevator_model, with_servo, zoh

__all__ = ["PID"]


class PID(TrimIntegralPolicy):
    """PID on pitch with rate-gyro derivative, back-calculation anti-windup, trim feedforward.

    Parameters
    ----------
    env : otter_gym env (single or vector, possibly wrapped)
        Read for dt, the nominal parameters and the actuator only.
    kp : float, default 10.0, in (0, 200]
        Proportional gain [rad of elevator per rad of pitch error].
    ki : float, default 16.0, in [0, 200]
        Integral gain [rad/(rad·s)]; 0 disables the integrator.
    kd : float, default 4.0, in [0, 50]
        Derivative gain on ``q − θ̇r`` [rad/(rad/s)].
    tracking_time_s : float or None, default None (= sqrt(Ti·Td)), in (0, 100]
        Back-calculation time constant Tt [s].
    integral_zone_deg : float, default 1.5, in (0, 90]
        Conditional integration: ξ integrates only while |e| is below this [deg].
    accel_feedforward : bool, default True
        Add the nominal inversion θ̈r/(bV²) of the reference's pitch acceleration.
    schedule_airspeed : bool, default True
        Scale the feedback by (V0/V)², clipped to [0.5, 2].
    design_alpha_deg : float, default 2.0, in the nominal trim range
        Trim angle of attack of the design point (sets V0 and the report's linear model).
    """

    def __init__(
        self,
        env: Any,
        kp: float = 10.0,
        ki: float = 16.0,
        kd: float = 4.0,
        tracking_time_s: float | None = None,
        integral_zone_deg: float = 1.5,
        accel_feedforward: bool = True,
        schedule_airspeed: bool = True,
        design_alpha_deg: float = 2.0,
    ):
        super().__init__(env)
        self.kp = check_number("kp", kp, 0.0, 200.0, low_open=True)
        self.ki = check_number("ki", ki, 0.0, 200.0)
        self.kd = check_number("kd", kd, 0.0, 50.0)
        if tracking_time_s is None:
            ti = self.kp / self.ki if self.ki > 0 else math.inf
            td = self.kd / self.kp
            tt = math.sqrt(ti * td) if td > 0 and math.isfinite(ti) else (ti if math.isfinite(ti) else 1.0)
            self.tracking_time_s = float(min(max(tt, 10 * self.plant.dt), 100.0))
        else:
            self.tracking_time_s = check_number("tracking_time_s", tracking_time_s, 0.0, 100.0, low_open=True)
        zone = check_number("integral_zone_deg", integral_zone_deg, 0.0, 90.0, low_open=True) * DEG
        self._init_feedforward(check_bool("accel_feedforward", accel_feedforward), self.tracking_time_s, zone)
        self.schedule_airspeed = check_bool("schedule_airspeed", schedule_airspeed)
        p = self.plant.params
        self.design_alpha = check_number("design_alpha_deg", design_alpha_deg, -10.0, 15.0) * DEG
        self.design_theta = theta_at_alpha(self.design_alpha, p)
        self.V0 = float(np.interp(self.design_theta, self._trim.grid, self._trim.V))

    def _act(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        V = obs[:, ObsIndex.V]
        e = obs[:, ObsIndex.THETA] - obs[:, ObsIndex.THETA_REF]
        edot = obs[:, ObsIndex.Q] - obs[:, ObsIndex.THETA_REF_DOT]
        ff = self._feedforward(obs)[0]
        Vs = np.maximum(V, 1.0)
        s = np.clip((self.V0 / Vs) ** 2, 0.5, 2.0) if self.schedule_airspeed else 1.0
        fb = self.kp * e + self.ki * self._xi + self.kd * edot
        # in the scaled loop the integral gain of ξ is s·Ki
        return self._saturate_and_integrate(ff + s * fb, e, s * self.ki)

    # -- design documentation ----------------------------------------------------------------
    def design_report(self) -> dict:
        """Linear analysis at the design point: closed-loop poles and loop margins.

        Model: nominal linearisation at the design trim, segments commanded together, 20 ms
        servo (the actuator's time constant), ZOH at dt; controller: this class's discrete
        law without saturation, scheduling at s = 1.  Returns ``z_poles`` (discrete),
        ``s_poles`` (= ln z / dt), ``gain_margin_db``, ``phase_margin_deg``,
        ``crossover_rad_s`` (loop broken at the elevator command) and ``stable``.
        """
        dt = self.plant.dt
        A, b, _, _ = elevator_model(self.design_theta, self.plant.params)
        As, bs = with_servo(A, b, self.plant.actuator.servo_time_constant_s)
        Ad, Bd = zoh(As, bs, dt)
        n = Ad.shape[0]
        # output rows θ (index 2) and q (index 3) of the (servo-)augmented state
        K = np.zeros(n)
        K[2], K[3] = self.kp, self.kd
        # closed loop with integrator: x+ = Ad x + Bd u, ξ+ = ξ + dt θ, u = K x + Ki ξ
        Acl = np.zeros((n + 1, n + 1))
        Acl[:n, :n] = Ad + Bd @ K[None, :]
        Acl[:n, n] = Bd[:, 0] * self.ki
        Acl[n, :n] = dt * (np.arange(n) == 2)
        Acl[n, n] = 1.0
        z = np.linalg.eigvals(Acl)
        I = np.eye(n)

        def loop(zz: complex) -> complex:
            G = np.linalg.solve(zz * I - Ad, Bd[:, 0])  # x(z)/u(z)
            C = self.kp + self.ki * dt / (zz - 1.0)
            return -(C * G[2] + self.kd * G[3])  # u = +K y, so the return ratio is −K G

        m = discrete_margins(loop, dt)
        with np.errstate(divide="ignore"):
            s = np.log(z.astype(complex)) / dt
        return {"design_theta_deg": self.design_theta / DEG, "V0": self.V0, "z_poles": z, "s_poles": s,
                "stable": bool(np.all(np.abs(z) < 1.0)), **m}  # fmt: skip
