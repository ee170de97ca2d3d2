"""Rendering of the actuator state with matplotlib.

* ``"rgb_array"`` -- an off-screen Agg figure (no display needed); :meth:`Renderer.render`
  returns a ``uint8`` array of shape ``(H, W, 3)`` (600 x 1000 px at the defaults).
* ``"human"`` -- the same drawing in an interactive matplotlib window (``pyplot``,
  imported only when the first frame is drawn, so constructing an env with
  ``render_mode="human"`` on a headless machine is harmless).

The frame shows, left, a schematic of the diaphragm apex moving towards the valve seat
with the jet opening, the voltage, the chamber pressures and the ambient pressure;
right, the recent traces of opening against target and of the voltage.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Renderer", "TraceHistory", "draw_frame", "RENDER_HISTORY", "RENDER_FPS"]

RENDER_HISTORY = 250  # steps of trace kept for the frame (5 ms at the default dt)
RENDER_FPS = 30
#: the render modes of both environments (their ``metadata["render_modes"]``)
RENDER_MODES = ("human", "rgb_array")
_FIGSIZE = (10.0, 6.0)  # [in]
_DPI = 100


def draw_frame(fig, snap: dict[str, Any]) -> None:
    """Draw the state ``snap`` (see :func:`piezohyd_gym.envs.functional.snapshot`, with the
    traces of :meth:`TraceHistory.row`) into the matplotlib figure."""
    fig.clear()
    gs = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.6), hspace=0.35, wspace=0.25)
    ax = fig.add_subplot(gs[:, 0])
    mm = 1e3
    R = snap["diaphragm_radius_m"] * mm
    gap = snap["seat_gap_m"] * mm
    dj = snap["jet_diameter_m"] * mm
    u = snap["displacement"] * mm
    if not np.isfinite(u):
        u = 0.0
    xs = np.linspace(-R, R, 81)
    ax.fill_between(xs, -0.6, u * (1.0 - (xs / R) ** 2), color="0.55", alpha=0.8, label="diaphragm")
    ax.plot([-2.2 * R, -R], [0, 0], color="k", lw=3)
    ax.plot([R, 2.2 * R], [0, 0], color="k", lw=3)
    ax.plot([-2.2 * R, -dj / 2], [gap, gap], color="tab:red", lw=4, label="seat")
    ax.plot([dj / 2, 2.2 * R], [gap, gap], color="tab:red", lw=4)
    op = snap["opening"]
    if np.isfinite(op) and op > 0:
        ax.arrow(
            0,
            gap,
            0,
            0.5,
            width=dj * 0.4 * op,
            color="tab:blue",
            alpha=0.3 + 0.7 * op,
            length_includes_head=True,
            head_length=0.15,
        )
    ax.set_xlim(-2.2 * R, 2.2 * R)
    ax.set_ylim(-0.6, gap + 0.8)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("height [mm]")
    ax.set_title("actuator", fontsize=10)
    text = (
        f"t = {snap['step'] * snap['dt'] * 1e3:.3f} ms\n"
        f"V = {snap['voltage']:.0f} V\n"
        f"disp. = {u * 1e3:.1f} um\n"
        f"opening = {op:.3f}\n"
        f"target = {snap['target']:.3f}\n"
        f"P1-Pr = {snap['pressure1'] / 1e3:.1f} kPa\n"
        f"P2-Pr = {snap['pressure2'] / 1e3:.1f} kPa\n"
        f"P0 = {snap['ambient_pressure'] / 1e3:.0f} kPa"
    )
    ax.text(0.02, 0.98, text, transform=ax.transAxes, va="top", fontsize=8, family="monospace")

    a1 = fig.add_subplot(gs[0, 1])
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    ho = snap.get("hist_opening")
    if ho is not None:
        n = ho.size
        t = (np.arange(n) - (n - 1) + snap["step"]) * snap["dt"] * 1e3
        a1.plot(t, snap["hist_target"], color="tab:orange", ls="--", label="target")
        a1.plot(t, ho, color="tab:blue", label="opening")
        a2.plot(t, snap["hist_voltage"], color="tab:green")
    a1.set_ylim(-0.05, 1.05)
    a1.set_ylabel("opening [-]")
    a1.legend(loc="upper left", fontsize=8)
    a2.set_ylim(-0.02 * snap["max_voltage"], 1.05 * snap["max_voltage"])
    a2.set_ylabel("voltage [V]")
    a2.set_xlabel("t [ms]")


class TraceHistory:
    """The last ``length`` samples of opening, target and voltage of ``n`` envs (render state).

    Kept by the env shells only when they render; NaN where no sample is yet.
    """

    def __init__(self, n: int, length: int = RENDER_HISTORY):
        self.opening = np.full((n, length), np.nan)
        self.target = np.full((n, length), np.nan)
        self.voltage = np.full((n, length), np.nan)

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Forget the traces of the rows ``mask`` (all if ``None``): a new episode."""
        rows = slice(None) if mask is None else mask
        for h in (self.opening, self.target, self.voltage):
            h[rows] = np.nan

    def push(self, opening: np.ndarray, target: np.ndarray, voltage: np.ndarray) -> None:
        """Append one sample (n,) of each trace."""
        for h, v in ((self.opening, opening), (self.target, target), (self.voltage, voltage)):
            h[:, :-1] = h[:, 1:]
            h[:, -1] = v

    def row(self, i: int) -> dict[str, np.ndarray]:
        """The traces of row ``i`` (copies), keys ``hist_opening``, ``hist_target``, ``hist_voltage``."""
        return {
            "hist_opening": self.opening[i].copy(),
            "hist_target": self.target[i].copy(),
            "hist_voltage": self.voltage[i].copy(),
        }


class Renderer:
    """Draws frames for one render mode (``"rgb_array"`` or ``"human"``)."""

    def __init__(self, render_mode: str, fps: int = RENDER_FPS):
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
        self.render_mode = render_mode
        self.fps = fps
        self._fig = None
        self._canvas = None

    def render(self, snap: dict[str, Any]) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            if self._fig is None:
                from matplotlib.backends.backend_agg import FigureCanvasAgg
                from matplotlib.figure import Figure

                self._fig = Figure(figsize=_FIGSIZE, dpi=_DPI)
                self._canvas = FigureCanvasAgg(self._fig)
            draw_frame(self._fig, snap)
            self._canvas.draw()
            return np.asarray(self._canvas.buffer_rgba())[..., :3].copy()
        import matplotlib.pyplot as plt  # human mode only

        if self._fig is None:
            plt.ion()
            self._fig = plt.figure(figsize=_FIGSIZE, dpi=_DPI)
        draw_frame(self._fig, snap)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self.fps)
        return None

    def close(self) -> None:
        if self._fig is not None and self.render_mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = None
        self._canvas = None
