"""Matplotlib rendering: an attitude sketch beside the error-in-envelope strip."""

from __future__ import annotations

import math

import numpy as np

from . import kernel as K

DEG = math.pi / 180.0

# a side view of a high-wing twin (nose at +x, metres, body axes with z up for drawing)
_FUSELAGE = np.array([[7.6, 0.0], [7.2, 0.45], [5.6, 0.85], [4.6, 1.05], [-4.5, 0.9], [-6.2, 0.85], [-7.5, 3.3],
                      [-8.3, 3.3], [-8.0, 0.7], [-8.3, 0.35], [-6.5, -0.1], [-4.0, -0.55], [5.8, -0.75],
                      [7.2, -0.45]])  # fmt: skip
_WING = np.array([[2.6, 1.05], [2.2, 1.35], [0.2, 1.35], [-0.6, 1.1]])
_STABILISER = np.array([[-6.6, 0.55], [-8.2, 0.55]])
_HINGE = np.array([-8.2, 0.55])


class PitchRenderer:
    """Draws frames for ``render_mode`` ``"rgb_array"`` (uint8 H×W×3) or ``"human"`` (a window)."""

    def __init__(self, mode: str, actuator, width_px: int = 800, height_px: int = 360):
        import matplotlib

        self.mode = mode
        self.actuator = actuator
        if mode == "human":
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            self.fig = plt.figure(figsize=(width_px / 100, height_px / 100), dpi=100)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100)
            FigureCanvasAgg(self.fig)
        del matplotlib
        gs = self.fig.add_gridspec(1, 2, width_ratios=(1, 1.6), left=0.04, right=0.98, bottom=0.14, top=0.88)
        self.ax_att = self.fig.add_subplot(gs[0])
        self.ax_err = self.fig.add_subplot(gs[1])

    def draw(self, history: np.ndarray, episode):
        t = history[:, K.O_TIME]
        now = history[-1]
        theta, ref = now[K.O_THETA], now[K.O_REF]
        ax = self.ax_att
        ax.clear()
        ax.set_xlim(-10, 10)
        ax.set_ylim(-7, 7)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.axhspan(-7, 0, color="#c8a97e", zorder=0)
        ax.axhspan(0, 7, color="#bcd7ef", zorder=0)
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        body = _FUSELAGE @ rot.T
        ax.fill(body[:, 0], body[:, 1], color="#f4f4f4", ec="#333333", lw=1.2, zorder=3)
        wing = _WING @ rot.T
        ax.fill(wing[:, 0], wing[:, 1], color="#d9d9d9", ec="#333333", lw=1.0, zorder=4)
        stab = _STABILISER @ rot.T
        ax.plot(stab[:, 0], stab[:, 1], color="#333333", lw=3, zorder=4)
        # the two elevator segments behind the hinge, at their applied deflections
        # (trailing edge down is positive: the trailing edge moves down, i.e. -z in the drawing)
        hinge = _HINGE @ rot.T
        for j, (col, label) in enumerate((("#d62728", "seg 1"), ("#1f77b4", "seg 2"))):
            dj = now[K.O_ELEV1 + j]
            tip = hinge + (1.5 - 0.3 * j) * np.array([-math.cos(theta + dj), -math.sin(theta + dj)])
            ax.plot([hinge[0], tip[0]], [hinge[1], tip[1]], color=col, lw=3 - j, zorder=5, label=label)
        r = 9.5
        ax.plot([-r * math.cos(ref), r * math.cos(ref)], [-r * math.sin(ref), r * math.sin(ref)], "--",
                color="#2ca02c", lw=1.5, zorder=2, label="θr")  # fmt: skip
        ax.set_title(f"θ = {theta / DEG:+.2f}°   θr = {ref / DEG:+.2f}°", fontsize=10)
        ax.legend(loc="upper left", fontsize=7, framealpha=0.7)
        faults = [f for f in episode.faults if f.onset_s <= now[K.O_TIME]]
        if faults:
            txt = ", ".join(f"seg{f.segment + 1} {f.kind}" for f in faults)
            ax.text(0, -6.4, "fault: " + txt, ha="center", fontsize=8, color="#8b0000")

        ax = self.ax_err
        ax.clear()
        ax.fill_between(t, history[:, K.O_LOWER] / DEG, history[:, K.O_UPPER] / DEG, color="#2ca02c", alpha=0.2,
                        label="scored envelope")  # fmt: skip
        ax.plot(t, history[:, K.O_ERROR] / DEG, color="k", lw=1.2, label="e = θ − θr")
        viol = history[:, K.O_COST] > 0
        if viol.any():
            ax.plot(t[viol], history[viol, K.O_ERROR] / DEG, "r.", ms=3, label="outside")
        for f in episode.faults:
            ax.axvline(f.onset_s, color="#8b0000", lw=0.8, ls=":")
        ax.set_xlim(0, max(episode.duration_s, float(t[-1])))
        span = max(2.0, 1.1 * float(np.max(np.abs(history[:, K.O_ERROR]))) / DEG)
        ax.set_ylim(-span, span)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("tracking error [deg]")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
        ax.set_title(f"scenario {episode.scenario}, t = {now[K.O_TIME]:.2f} s", fontsize=10)
        if self.mode == "human":
            self.fig.canvas.draw_idle()
            self._plt.pause(1e-3)
            return None
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        if self.mode == "human":
            self._plt.close(self.fig)
        self.fig = None
