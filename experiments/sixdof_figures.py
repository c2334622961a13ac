"""The whole aircraft against JSBSim, as figures: 10 s open-loop flights of both from the same trim.

Run ``otter-gym sixdof-figures`` (or ``python -m experiments.sixdof_figures``; needs ``jsbsim``). Read top to
bottom:

1. JSBSim's DHC-6 is trimmed at 130 kt and 5 000 ft (at the equator, heading north: see
   ``tests/test_sixdof_jsbsim.py`` for why), its integrators on Adams–Bashforth 3.
2. Four inputs, one flight each: a doublet of ±0.15 of the command on the elevator, the aileron and the
   rudder, and an asymmetric throttle step (left to 1, right to 0.3 at 1 s).
3. Both simulators fly each input for 10 s. For the doublets this model takes JSBSim's propulsive force and
   moment; for the throttle step each flies its own engines.
4. One figure, ``docs/figures/sixdof_vs_jsbsim.png``: a row per input, and in it the airspeed, pitch, bank,
   sideslip and the rate of the axis the input drives, from both.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

DOUBLET = 0.15
"""The doublet's amplitude, as a fraction of the command's travel (1 s each way, from t = 1 s)."""
EARTH_RATE = 7.292115e-5  # [rad/s], JSBSim's (WGS84)
AB3 = 4  # JSBSim's FGPropagate::eAdamsBashforth3


def trimmed_jsbsim(kts: float, h_ft: float, speed: str = "vc-kts"):
    """JSBSim's DHC-6 after its full trim at ``kts`` (``speed``: calibrated ``vc-kts`` or true ``vt-kts``) and
    ``h_ft``, at the equator heading north, on Adams–Bashforth 3, engines running (one frame before the N1 reset
    JSBSim's turboprop makes after a trim)."""
    import jsbsim

    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_model("DHC6")
    for k in ("rate/rotational", "rate/translational", "position/rotational", "position/translational"):
        fdm[f"simulation/integrator/{k}"] = AB3
    fdm["ic/h-sl-ft"], fdm[f"ic/{speed}"], fdm["ic/gamma-deg"], fdm["ic/psi-true-deg"] = h_ft, kts, 0.0, 0.0
    fdm["ic/lat-geod-deg"] = 0.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    for i in range(2):
        fdm[f"fcs/throttle-cmd-norm[{i}]"] = 0.7
        fdm[f"fcs/mixture-cmd-norm[{i}]"] = 1.0
        fdm[f"fcs/advance-cmd-norm[{i}]"] = 1.0
    fdm.run_ic()
    for _ in range(240):
        fdm.run()
    fdm["simulation/do_simple_trim"] = 1
    return fdm


def fly(case: str, seconds: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, float]]:
    """(time, this model's, JSBSim's) observed (V, α, β, p, q, r, φ, θ, ψ, h) over ``seconds`` of ``case``
    (``elevator``, ``aileron``, ``rudder`` or ``throttle``), and for ``throttle`` the engines' largest relative
    differences (N1, propeller speed, summed thrust)."""
    from otter_gym.sixdof import load_dhc6
    from otter_gym.sixdof.atmosphere import isa_jit
    from otter_gym.sixdof.propulsion import (
        E_N1,
        E_PITCH,
        E_RPM,
        E_THROTTLE,
        N_ENGINE_STATE,
        load_propulsion,
        propulsion_step_jit,  # fmt: skip
        propulsion_tables,
    )
    from otter_gym.sixdof.rigid_body import RigidBody, euler_from_quaternion, quaternion_from_euler, rk4_step_jit
    from otter_gym.units import FT, LBF

    d = load_dhc6()
    fdm = trimmed_jsbsim(130.0, 5000.0)
    fdm.run()  # JSBSim sets N1 to idle in the first frame after a trim (FGTurboProp::Calculate): start after it
    gravity = fdm["accelerations/gravity-ft_sec2"] * FT - EARTH_RATE**2 * fdm["position/radius-to-vehicle-ft"] * FT
    body = RigidBody(d, gravity_mps2=gravity)
    tables = propulsion_tables(d, load_propulsion(d))
    engines = np.zeros((2, N_ENGINE_STATE))
    for e in range(2):
        engines[e, E_N1] = fdm[f"propulsion/engine[{e}]/n1"]
        engines[e, E_RPM] = fdm[f"propulsion/engine[{e}]/propeller-rpm"]
        engines[e, E_PITCH] = fdm[f"propulsion/engine[{e}]/blade-angle"]
        engines[e, E_THROTTLE] = fdm[f"fcs/throttle-cmd-norm[{e}]"]
    trim_throttle = engines[:, E_THROTTLE].copy()

    def state() -> np.ndarray:
        q = quaternion_from_euler(fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"])
        return np.array([0.0, 0.0, -fdm["position/h-sl-ft"] * FT, *(fdm[f"velocities/{k}-fps"] * FT for k in "uvw"),
                         *q, *(fdm[f"velocities/{k}-rad_sec"] for k in "pqr")])  # fmt: skip

    def observed(x: np.ndarray) -> np.ndarray:
        u, v, w = x[3:6]
        vt = math.sqrt(u * u + v * v + w * w)
        return np.array([vt, math.atan2(w, u), math.asin(v / vt), *x[10:13], *euler_from_quaternion(x[6:10]), -x[2]])

    dt = fdm["simulation/dt"]
    trim_cmd = fdm[f"fcs/{case}-cmd-norm"] if case != "throttle" else 0.0
    x = state()
    times, ours, theirs = [], [], []
    engine_error = {"n1": 0.0, "rpm": 0.0, "thrust": 0.0}
    propulsion = np.zeros(7)
    for k in range(round(seconds / dt)):
        t = k * dt
        if case == "throttle":
            throttle = np.array([1.0, 0.3]) if t >= 1.0 else trim_throttle
            for e in range(2):
                fdm[f"fcs/throttle-cmd-norm[{e}]"] = throttle[e]
        else:
            doublet = DOUBLET if 1.0 <= t < 2.0 else -DOUBLET if 2.0 <= t < 3.0 else 0.0
            fdm[f"fcs/{case}-cmd-norm"] = trim_cmd + doublet
        fdm.run()
        surfaces = np.array([fdm["fcs/elevator-pos-rad"], fdm["fcs/left-aileron-pos-rad"], fdm["fcs/rudder-pos-rad"],
                             fdm["fcs/flap-pos-deg"]])  # fmt: skip
        if case == "throttle":
            rho, a, _, pressure = isa_jit(-x[2])
            propulsion_step_jit(engines, throttle, 1.0, *x[3:6], *x[10:13], rho, a, pressure, dt, tables, propulsion)
            thrust = fdm["forces/fbx-prop-lbs"] * LBF
            engine_error["thrust"] = max(engine_error["thrust"], abs(propulsion[0] / thrust - 1))
            for e in range(2):
                for key, prop in (("n1", "n1"), ("rpm", "propeller-rpm")):
                    column = E_N1 if key == "n1" else E_RPM
                    engine_error[key] = max(engine_error[key],
                                            abs(engines[e, column] / fdm[f"propulsion/engine[{e}]/{prop}"] - 1))
        else:
            propulsion = np.array([*(fdm[f"forces/fb{a}-prop-lbs"] * LBF for a in "xyz"),
                                   *(fdm[f"moments/{a}-prop-lbsft"] * LBF * FT for a in "lmn"),
                                   fdm["systems/propulsion/thrust-coefficient"]])  # fmt: skip
        x = rk4_step_jit(x, surfaces, propulsion, body.body, body.tables, dt)
        times.append(t + dt)
        ours.append(observed(x))
        theirs.append(observed(state()))
    return np.array(times), np.array(ours), np.array(theirs), engine_error


CASES = {"elevator": ("elevator doublet", 4, "q"), "aileron": ("aileron doublet", 3, "p"),
         "rudder": ("rudder doublet", 5, "r"), "throttle": ("throttle: left 1, right 0.3 at 1 s", 5, "r")}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="otter-gym sixdof-figures", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="docs/figures/sixdof_vs_jsbsim.png", help="the figure's file")
    args = parser.parse_args(argv)
    import jsbsim
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = 180.0 / math.pi
    fig, axes = plt.subplots(len(CASES), 5, figsize=(17, 2.6 * len(CASES)), sharex=True)
    for row, (case, (title, rate_col, rate_name)) in enumerate(CASES.items()):
        t, ours, theirs, _ = fly(case)
        columns = [(0, "V [m/s]", 1.0), (7, "θ [deg]", deg), (6, "φ [deg]", deg), (2, "β [deg]", deg),
                   (rate_col, f"{rate_name} [deg/s]", deg)]  # fmt: skip
        for ax, (col, label, scale) in zip(axes[row], columns):
            ax.plot(t, theirs[:, col] * scale, color="0.6", lw=3.0, label=f"JSBSim {jsbsim.__version__}")
            ax.plot(t, ours[:, col] * scale, color="C0", lw=1.2, ls="--", label="otter_gym.sixdof")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[row, 0].set_title(title, loc="left", fontsize=10)
        print(f"{case}: largest differences " + ", ".join(
            f"{label.split()[0]} {np.abs(ours[:, col] - theirs[:, col]).max() * scale:.3g}"
            for col, label, scale in columns))  # fmt: skip
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("The whole aircraft against JSBSim, the same DHC-6 file: from JSBSim's trim at 130 kt calibrated, "
                 "5 000 ft, 10 s open loop (both spool down from JSBSim's post-trim N1 reset)",
                 fontsize=11)  # fmt: skip
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
