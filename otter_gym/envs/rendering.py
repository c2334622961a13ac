"""Rendering: an attitude sketch beside the error-in-envelope strip.

:class:`RasterRenderer` draws ``render_mode="rgb_array"`` frames with numpy alone in a few
milliseconds, so ``gymnasium.wrappers.RecordVideo`` records a 20 s episode (2 000 frames at the
env's ``render_fps`` = 1/dt, i.e. real time) faster than it plays.  :class:`PitchRenderer` is the
labelled matplotlib figure (``render_mode="human"``, or directly for a paper-quality frame).
"""

from __future__ import annotations

import math

import numpy as np

from ..units import DEG
from . import kernel as K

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


# --------------------------------------------------------------------------------------------------
# the fast frame: a numpy rasteriser, a few milliseconds per frame (render_mode="rgb_array")
# --------------------------------------------------------------------------------------------------

_SKY, _GROUND = np.array([188, 215, 239], np.uint8), np.array([200, 169, 126], np.uint8)
_BODY, _EDGE = np.array([244, 244, 244], np.uint8), np.array([51, 51, 51], np.uint8)
_SEG = (np.array([214, 39, 40], np.uint8), np.array([31, 119, 180], np.uint8))
_REF, _BAND = np.array([44, 160, 44], np.uint8), np.array([204, 230, 204], np.uint8)
_TRACE, _OUT, _FAULT = np.array([0, 0, 0], np.uint8), np.array([220, 0, 0], np.uint8), np.array([139, 0, 0], np.uint8)


def _fill_polygon(img, poly_px):
    """Fill a polygon (pixel coordinates x, y) into ``img`` by the even-odd rule, within its bounding box."""
    h, w = img.shape[:2]
    x0, y0 = max(int(poly_px[:, 0].min()), 0), max(int(poly_px[:, 1].min()), 0)
    x1, y1 = min(int(poly_px[:, 0].max()) + 1, w), min(int(poly_px[:, 1].max()) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 0), bool), (0, 0)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    px, py = xs + 0.5, ys + 0.5
    inside = np.zeros(px.shape, dtype=bool)
    a, b = poly_px, np.roll(poly_px, -1, axis=0)
    for (xa, ya), (xb, yb) in zip(a, b):
        crosses = (ya > py) != (yb > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < xint)
    return inside, (y0, x0)


def _draw_line(img, p, q, color, width=1, dashed=False):
    """A straight segment from ``p`` to ``q`` (pixels), ``width`` pixels wide, optionally dashed."""
    n = int(max(abs(q[0] - p[0]), abs(q[1] - p[1]))) * 2 + 2
    s = np.linspace(0.0, 1.0, n)
    if dashed:
        s = s[(np.arange(n) // 8) % 2 == 0]
    x = p[0] + s * (q[0] - p[0])
    y = p[1] + s * (q[1] - p[1])
    _draw_points(img, x, y, color, width)


def _draw_points(img, x, y, color, width=1):
    h, w = img.shape[:2]
    r = width // 2
    for dx in range(-r, width - r):
        for dy in range(-r, width - r):
            xi = np.rint(x).astype(np.int64) + dx
            yi = np.rint(y).astype(np.int64) + dy
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            img[yi[ok], xi[ok]] = color


def _polyline(img, x, y, color, width=1):
    """Connect the points (pixels) densely enough that no pixel is skipped."""
    if len(x) < 2:
        _draw_points(img, x, y, color, width)
        return
    steps = np.maximum(np.ceil(np.hypot(np.diff(x), np.diff(y))).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(x) - 1), steps)
    frac = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
    xs = x[seg] + frac * (x[seg + 1] - x[seg])
    ys = y[seg] + frac * (y[seg + 1] - y[seg])
    _draw_points(img, np.append(xs, x[-1]), np.append(ys, y[-1]), color, width)


class EnvelopeStrip:
    """One channel's tracking error in its scored envelope over the episode so far: the envelope (green band),
    the error (black; red where ``cost`` > 0) and the onsets (dark red dashed lines), on a fixed time axis of
    the episode's duration and an error axis of ±max(2°, 1.1·max|e|).

    It keeps the previous frame: a new frame of the same episode (``key``) and scale draws only the rows added
    since, so a frame per step stays cheap (the same pixels as drawing it whole)."""

    def __init__(self):
        self._cache: tuple | None = None  # (key, error span, rows drawn, complete columns, image)

    def draw(self, img, t, lower, upper, error, cost, onsets, duration_s: float, key) -> None:
        n = len(t)
        duration = max(duration_s, float(t[-1]), 1e-9)
        span = max(2.0 * DEG, 1.1 * float(np.max(np.abs(error))))
        cache = self._cache
        if cache is not None and cache[0] is key and cache[1] == span and cache[2] <= n:
            # continue: the band from the first incomplete column, the trace from a few pixels
            # before it (what the band there painted over is drawn again)
            col0 = cache[3]
            w = img.shape[1]
            start = max(int(np.searchsorted(t, (col0 - 3) / (w - 1) * duration)) - 1, 0)
            img[:] = cache[4]
        else:
            start, col0 = 0, 0
            img[:] = 255
        cols = self._draw(img, t, lower, upper, error, cost, onsets, start, col0, duration, span)
        self._cache = (key, span, n, cols, img.copy())

    @staticmethod
    def _draw(img, t, lower, upper, error, cost, onsets, start, col0, duration, span) -> int:
        """Draw rows ``start:`` and the band's columns from ``col0``; returns the number of columns whose band
        is complete."""
        h, w = img.shape[:2]
        pad = 6

        def ypx(v):
            return (h - 1) / 2.0 - v / span * ((h - 1) / 2.0 - pad)

        cols = np.arange(w)
        tc = cols / (w - 1) * duration
        done = int(np.count_nonzero(tc <= t[-1]))
        drawn = cols[col0:done]
        if len(drawn):  # the band: per pixel column, the rows between the envelope's sides
            lo = ypx(np.interp(tc[drawn], t, lower))
            up = ypx(np.interp(tc[drawn], t, upper))
            rows = np.arange(h)[:, None]
            band = (rows >= up[None, :]) & (rows <= lo[None, :])
            sub = img[:, drawn]
            sub[band] = _BAND
            img[:, drawn] = sub
        zero = round(ypx(0.0))
        img[zero, drawn] = np.array([200, 200, 200], np.uint8)
        for onset in onsets:
            if t[start] <= onset <= t[-1] or (start == 0 and onset <= t[-1]):
                x = onset / duration * (w - 1)
                _draw_line(img, (x, 0), (x, h - 1), _FAULT, 1, dashed=True)
        x = t[start:] / duration * (w - 1)
        y = ypx(error[start:])
        _polyline(img, x, y, _TRACE, 2)
        out = cost[start:] > 0
        if out.any():
            _draw_points(img, x[out], y[out], _OUT, 3)
        return done


class RasterRenderer:
    """Frames for ``render_mode="rgb_array"`` drawn with numpy alone (a few ms per frame).

    Left, the attitude: sky and ground, the aircraft pitched by θ with its two elevator segments
    at their applied deflections (red: segment 1, blue: segment 2) and the reference attitude θr
    dashed in green.  Right, the episode so far: the scored envelope (green band), the tracking
    error e (black; red where outside the envelope) and the fault onsets (dark red lines), on a
    fixed time axis of the episode's duration and an error axis of ±max(2°, 1.1·max|e|).  No
    text: the matplotlib figure (:class:`PitchRenderer`, ``render_mode="human"``) has the labels.
    """

    def __init__(self, actuator, width_px: int = 560, height_px: int = 240):
        self.actuator = actuator
        self.w, self.h = int(width_px), int(height_px)
        self.att = self.h  # the attitude panel is square
        self._strip_panel = EnvelopeStrip()

    def draw(self, history: np.ndarray, episode) -> np.ndarray:
        img = np.empty((self.h, self.w, 3), dtype=np.uint8)
        self._attitude(img[:, : self.att], history[-1])
        self._strip(img[:, self.att :], history, episode)
        return img

    def _attitude(self, img, now):
        n = img.shape[0]
        scale = n / 24.0  # 24 m across the panel (the aircraft is 16 m long)
        img[: n // 2] = _SKY
        img[n // 2 :] = _GROUND

        def px(pts):  # metres (x forward, z up) → pixels
            return np.column_stack([n / 2 + pts[:, 0] * scale, n / 2 - pts[:, 1] * scale])

        theta, ref = float(now[K.O_THETA]), float(now[K.O_REF])
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        r = 9.5
        _draw_line(img, px(np.array([[-r * math.cos(ref), -r * math.sin(ref)]]))[0],
                   px(np.array([[r * math.cos(ref), r * math.sin(ref)]]))[0], _REF, 2, dashed=True)  # fmt: skip
        for poly, color in ((_FUSELAGE, _BODY), (_WING, np.array([217, 217, 217], np.uint8))):
            p = px(poly @ rot.T)
            mask, (y0, x0) = _fill_polygon(img, p)
            img[y0 : y0 + mask.shape[0], x0 : x0 + mask.shape[1]][mask] = color
            _polyline(img, np.append(p[:, 0], p[0, 0]), np.append(p[:, 1], p[0, 1]), _EDGE)
        stab = px(_STABILISER @ rot.T)
        _draw_line(img, stab[0], stab[1], _EDGE, 3)
        hinge = _HINGE @ rot.T
        for j in range(2):
            dj = float(now[K.O_ELEV1 + j])
            tip = hinge + (1.5 - 0.3 * j) * np.array([-math.cos(theta + dj), -math.sin(theta + dj)])
            p = px(np.array([hinge, tip]))
            _draw_line(img, p[0], p[1], _SEG[j], 3 - j)

    def _strip(self, img, history, episode):
        self._strip_panel.draw(img, history[:, K.O_TIME], history[:, K.O_LOWER], history[:, K.O_UPPER],
                               history[:, K.O_ERROR], history[:, K.O_COST], [f.onset_s for f in episode.faults],
                               float(episode.duration_s), episode)  # fmt: skip

    def close(self):
        pass


# --------------------------------------------------------------------------------------------------
# the whole aircraft (otter_gym/TwinOtter-v0): an attitude indicator beside the θ and φ strips
# --------------------------------------------------------------------------------------------------

WHOLE_AIRCRAFT_HISTORY = ("time", "error_theta", "error_phi", "beta", "cost", "theta_bound_lower",
                          "theta_bound_upper", "phi_bound_lower", "phi_bound_upper", "theta", "phi", "theta_ref",
                          "phi_ref", "theta_outside", "phi_outside")  # fmt: skip
"""The columns of a row of :class:`AttitudeRenderer`'s history (SI units, radians; the first nine as the env's
info, ``*_outside`` 1.0 where that channel's error is outside its scored envelope)."""
_H = {name: k for k, name in enumerate(WHOLE_AIRCRAFT_HISTORY)}
_PITCH_SCALE_PX_PER_RAD = 4.0 / DEG  # the indicator's pitch ladder: 4 pixels a degree
_SYMBOL = np.array([255, 200, 0], np.uint8)


class AttitudeRenderer:
    """Frames of the whole aircraft for ``render_mode="rgb_array"`` (uint8 H×W×3), numpy alone.

    Left, an attitude indicator as a pilot sees it: the horizon banked by φ and moved by θ (4 px a degree),
    the reference attitude (φr, θr) as a dashed green horizon, and the aircraft symbol fixed in the middle.
    Right, the θ error (top) and the φ error (bottom) in their scored envelopes (:class:`EnvelopeStrip`; the
    surface faults' and the engine failure's onsets dashed).  No text.
    """

    def __init__(self, width_px: int = 560, height_px: int = 240):
        self.w, self.h = int(width_px), int(height_px)
        self.att = self.h
        self._strips = (EnvelopeStrip(), EnvelopeStrip())

    def draw(self, history: np.ndarray, onsets: list[float], duration_s: float, key) -> np.ndarray:
        """A frame of the episode ``key`` so far: ``history`` (rows of :data:`WHOLE_AIRCRAFT_HISTORY`),
        ``onsets`` [s] of its faults, ``duration_s`` its length."""
        img = np.empty((self.h, self.w, 3), dtype=np.uint8)
        self._indicator(img[:, :self.att], history[-1])
        right = img[:, self.att:]
        half = self.h // 2
        right[half - 1:half + 1] = _EDGE
        for strip, (top, bottom), c in ((self._strips[0], (0, half - 1), "theta"),
                                        (self._strips[1], (half + 1, self.h), "phi")):  # fmt: skip
            e = history[:, _H["error_" + c]]
            strip.draw(right[top:bottom], history[:, _H["time"]], history[:, _H[c + "_bound_lower"]],
                       history[:, _H[c + "_bound_upper"]], e, history[:, _H[c + "_outside"]], onsets, duration_s,
                       key)  # fmt: skip
        return img

    def _indicator(self, img, now):
        n = img.shape[0]
        c = (n - 1) / 2.0
        ys, xs = np.mgrid[0:n, 0:n]
        phi, theta = float(now[_H["phi"]]), float(now[_H["theta"]])
        # y up, from the middle: the horizon of a bank φ and a pitch θ is the line of normal (−sin φ, cos φ)
        # (towards the sky) at −θ·k along it (pitched up, the horizon sinks)
        nx, ny = -math.sin(phi), math.cos(phi)
        sky = (xs - c) * nx + (c - ys) * ny + theta * _PITCH_SCALE_PX_PER_RAD > 0.0
        img[:] = _GROUND
        img[sky] = _SKY

        def line(bank, offset_px, half_px, color, width, dashed=False):
            """A segment of half-length ``half_px`` parallel to the horizon of ``bank``, ``offset_px`` along its
            normal from the middle."""
            ox, oy = -math.sin(bank) * offset_px, math.cos(bank) * offset_px
            dx, dy = math.cos(bank) * half_px, math.sin(bank) * half_px
            _draw_line(img, (c + ox - dx, c - (oy - dy)), (c + ox + dx, c - (oy + dy)), color, width, dashed)

        for deg in (-10, -5, 5, 10):  # the pitch ladder
            line(phi, (deg * DEG - theta) * _PITCH_SCALE_PX_PER_RAD, (0.2 if deg % 10 == 0 else 0.12) * n, _BODY, 1)
        # the reference's horizon: where the horizon would be at (φr, θr); on it, the two lines are one
        line(float(now[_H["phi_ref"]]), -float(now[_H["theta_ref"]]) * _PITCH_SCALE_PX_PER_RAD, 0.45 * n, _REF, 2,
             dashed=True)  # fmt: skip
        # the aircraft symbol: fixed wings and a centre dot
        w = 0.22 * n
        _draw_line(img, (c - w, c), (c - 0.06 * n, c), _SYMBOL, 4)
        _draw_line(img, (c + 0.06 * n, c), (c + w, c), _SYMBOL, 4)
        _draw_points(img, np.array([c]), np.array([c]), _SYMBOL, 5)

    def close(self):
        pass
