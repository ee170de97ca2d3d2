"""Regenerate the two figures of the README and the docs: ``python docs/make_figures.py``.

* ``docs/img/actuator.png`` -- a labelled schematic of the actuator and the microjet valve
  (not to scale), drawn with matplotlib patches;
* ``docs/img/episode.png`` -- one episode of ``PiezoHydraulic-v0`` driven by the shipped
  inverse-hysteresis feedforward + disturbance observer: target and opening, and the stack
  voltage, against time.

Only the public API is used (``gymnasium.make`` after ``import piezohyd_gym`` and the
controller classes of ``piezohyd_gym.agents.controllers``).  Takes a few seconds once the
numba kernels are cached (about 35 s on the very first run, which compiles them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import numpy as np

IMG = Path(__file__).resolve().parent / "img"

OIL = "#f3d27a"
AIR = "#dcecf8"
METAL = "#b9bec4"
RUBBER = "#333333"
PZT = "#d98c5f"

# the episode of the figure: a benchmark-like episode seed and a fixed ambient pressure
EPISODE_SEED = 10062
AMBIENT_PA = 400e3


def _label(ax, xy, text, xytext, ha="left"):
    ax.annotate(
        text,
        xy=xy,
        xytext=xytext,
        ha=ha,
        va="center",
        fontsize=9,
        arrowprops={"arrowstyle": "-", "color": "0.25", "lw": 0.8, "shrinkA": 0, "shrinkB": 2},
    )


def actuator_figure(path: Path) -> None:
    """The schematic: stack, piston, chamber 1, nozzle, chamber 2, diaphragm, seat, jet."""
    import matplotlib.pyplot as plt
    from matplotlib import patches

    fig, ax = plt.subplots(figsize=(8.0, 5.6))
    ax.set_aspect("equal")
    ax.axis("off")

    # housing (cylinder head), drawn as two side walls and a top with the converging nozzle
    wall = {"facecolor": METAL, "edgecolor": "0.3", "lw": 1.0}
    ax.add_patch(patches.Rectangle((-5.6, 0.0), 0.8, 8.2, **wall))
    ax.add_patch(patches.Rectangle((4.8, 0.0), 0.8, 8.2, **wall))
    ax.add_patch(patches.Rectangle((-5.6, -0.6), 11.2, 0.6, **wall))

    # PZT stack: layered block on the base
    for k in range(11):
        ax.add_patch(
            patches.Rectangle(
                (-1.9, 0.4 * k), 3.8, 0.4, facecolor=PZT if k % 2 == 0 else "#e8a87c", edgecolor="0.35", lw=0.5
            )
        )
    # piston on the stack
    ax.add_patch(patches.Rectangle((-4.75, 4.4), 9.5, 0.8, facecolor="#8d949b", edgecolor="0.25", lw=1.0))
    ax.annotate("", xy=(0, 5.9), xytext=(0, 5.25), arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.2})
    # chamber 1: the oil above the piston, converging to the orifice
    ch1 = patches.Polygon(
        [(-4.8, 5.2), (4.8, 5.2), (4.8, 6.6), (0.32, 8.2), (-0.32, 8.2), (-4.8, 6.6)],
        closed=True,
        facecolor=OIL,
        edgecolor="0.3",
        lw=1.0,
    )
    ax.add_patch(ch1)
    # the nozzle's solid shoulders
    ax.add_patch(patches.Polygon([(-4.8, 6.6), (-0.32, 8.2), (-5.6, 8.2), (-5.6, 6.6)], closed=True, **wall))
    ax.add_patch(patches.Polygon([(4.8, 6.6), (0.32, 8.2), (5.6, 8.2), (5.6, 6.6)], closed=True, **wall))
    # orifice (2.1 mm) through the top plate
    ax.add_patch(patches.Rectangle((-5.6, 8.2), 5.28, 0.7, **wall))
    ax.add_patch(patches.Rectangle((0.32, 8.2), 5.28, 0.7, **wall))
    ax.add_patch(patches.Rectangle((-0.32, 8.2), 0.64, 0.7, facecolor=OIL, edgecolor="none"))
    # chamber 2: a small oil volume under the diaphragm, in the cylindrical cavity
    ax.add_patch(patches.Rectangle((-1.25, 8.9), 2.5, 0.45, facecolor=OIL, edgecolor="0.3", lw=0.8))
    ax.add_patch(patches.Rectangle((-2.6, 8.9), 1.35, 2.4, **wall))
    ax.add_patch(patches.Rectangle((1.25, 8.9), 1.35, 2.4, **wall))
    # diaphragm: rubber membrane clamped at the cavity rim, bulging up (its apex x2)
    th = np.linspace(0, np.pi, 60)
    xs = 1.25 * np.cos(th)
    ys = 9.35 + 0.55 * np.sin(th)
    ax.fill_between(xs, 9.35, ys, color=OIL, lw=0)
    ax.plot(xs, ys, color=RUBBER, lw=3.0, solid_capstyle="butt")
    ax.annotate("", xy=(0, 10.35), xytext=(0, 9.95), arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.2})
    # supply plenum (air at the ambient pressure P0) above the diaphragm
    ax.add_patch(patches.Rectangle((-1.25, 9.9), 2.5, 1.4, facecolor=AIR, edgecolor="none"))
    ax.add_patch(patches.Rectangle((-0.35, 11.3), 0.7, 0.05, facecolor=AIR, edgecolor="none"))
    ax.add_patch(patches.Rectangle((2.6, 10.35), 2.2, 0.7, facecolor=AIR, edgecolor="0.3", lw=0.8))
    ax.annotate(
        "", xy=(1.3, 10.7), xytext=(4.6, 10.7), arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 1.2}
    )
    ax.add_patch(patches.Rectangle((1.25, 10.35), 1.35, 0.7, facecolor=AIR, edgecolor="none"))
    # valve seat: a ring around the jet orifice, 1 mm above the apex at rest
    ax.add_patch(patches.Rectangle((-2.6, 11.3), 2.2, 0.6, **wall))
    ax.add_patch(patches.Rectangle((0.4, 11.3), 2.2, 0.6, **wall))
    ax.add_patch(patches.Rectangle((-0.6, 11.15), 0.2, 0.15, facecolor="0.2"))
    ax.add_patch(patches.Rectangle((0.4, 11.15), 0.2, 0.15, facecolor="0.2"))
    ax.add_patch(patches.Rectangle((-0.4, 11.3), 0.8, 0.6, facecolor=AIR, edgecolor="none"))
    ax.annotate("", xy=(0, 12.8), xytext=(0, 11.4), arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 1.6})
    # accumulator line into chamber 1 (the internal bias pressure)
    ax.add_patch(patches.Rectangle((5.6, 5.7), 1.2, 0.35, facecolor=OIL, edgecolor="0.3", lw=0.8))

    lx = 7.2
    _label(ax, (-1.9, 2.2), "PZT stack, 44 layers, 0-1000 V\n(ferroelectric, HEM hysteresis)", (-9.8, 2.2), ha="left")
    _label(ax, (-4.75, 4.8), "piston (x1)", (-9.8, 4.8))
    _label(ax, (-3.0, 5.8), "chamber 1: oil, P1", (-9.8, 6.3))
    _label(ax, (-0.32, 8.55), "converging nozzle and\n2.1 mm orifice (resistance R_f)", (-9.8, 8.3))
    _label(ax, (-1.1, 9.1), "chamber 2: oil, P2", (-9.8, 9.6))
    _label(ax, (0.9, 9.75), "rubber diaphragm (Ogden), apex x2,\nin a cylindrical cavity", (lx, 8.9))
    _label(ax, (4.6, 10.7), "supply air at the ambient\npressure P0 (0-690 kPa)", (lx, 10.5))
    _label(ax, (0.5, 11.22), "valve seat: 1 mm from the apex\nat rest; it stops the diaphragm", (lx, 12.0))
    _label(ax, (0.0, 12.6), "microjet: 400 um orifice,\nopening = curtain / orifice area", (-9.8, 12.6))
    _label(ax, (6.8, 5.87), "accumulator:\nbias 406 kPa", (lx, 6.4))
    ax.text(0, 1.9, "V", ha="center", va="center", fontsize=11, color="k", weight="bold")
    ax.text(
        0.0,
        -1.3,
        "schematic, not to scale: the piston is 44.4 mm across, the diaphragm 2.5 mm",
        ha="center",
        fontsize=8,
        color="0.35",
    )
    ax.set_xlim(-10, 11.5)
    ax.set_ylim(-1.6, 13.2)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)


def run_episode(seed: int = EPISODE_SEED, ambient_pa: float = AMBIENT_PA) -> dict[str, np.ndarray]:
    """One episode of the inverse FF + DOB: time [ms], target, opening, voltage [V]."""
    import gymnasium as gym

    import piezohyd_gym  # noqa: F401  (registers PiezoHydraulic-v0)
    from piezohyd_gym.agents.controllers import InverseFeedforwardDOB

    env = gym.make("PiezoHydraulic-v0")
    cfg = env.unwrapped.config
    ctrl = InverseFeedforwardDOB.from_env_config(cfg)  # the gains the benchmark uses
    obs, info = env.reset(seed=seed, options={"ambient_pressure": ambient_pa})
    state, start = None, np.array([True])
    rec = []
    done = False
    while not done:
        action, state = ctrl.predict(obs, state=state, episode_start=start)
        start = np.array([False])
        obs, _, terminated, truncated, info = env.step(action)
        rec.append((info["target"], info["opening"], info["voltage"]))
        done = terminated or truncated
    env.close()
    target, opening, voltage = np.array(rec, float).T
    t_ms = (np.arange(len(rec)) + 1) * cfg.dt * 1e3
    return {"t_ms": t_ms, "target": target, "opening": opening, "voltage": voltage}


def episode_figure(path: Path) -> float:
    """The episode figure; returns the episode's settled RMSE."""
    import matplotlib.pyplot as plt

    ep = run_episode()
    t = ep["t_ms"]
    settled = t > 2.0
    rmse = float(np.sqrt(np.mean((ep["opening"][settled] - ep["target"][settled]) ** 2)))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.6, 4.6), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for a in (a1, a2):
        a.axvspan(0, 2.0, color="0.92", lw=0)
    a1.plot(t, ep["target"], color="k", lw=1.0, ls="--", label="target")
    a1.plot(t, ep["opening"], color="tab:blue", lw=1.3, label="opening")
    a1.set_ylabel("jet opening [-]")
    a1.set_ylim(-0.05, 1.08)
    a1.legend(loc="lower right", fontsize=8, ncol=2, framealpha=0.9)
    a2.text(1.0, 120, "start-up\n(first 2 ms)", fontsize=8, color="0.35", ha="center", va="center")
    a1.set_title(
        f"PiezoHydraulic-v0, inverse FF + DOB, episode seed {EPISODE_SEED}, "
        f"ambient {AMBIENT_PA / 1e3:.0f} kPa: settled RMSE {rmse:.3f}",
        fontsize=9,
    )
    a2.plot(t, ep["voltage"], color="tab:red", lw=1.1)
    a2.set_ylabel("stack voltage [V]")
    a2.set_ylim(0, None)
    a2.set_xlabel("time [ms]")
    a2.set_xlim(0, t[-1])
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rmse


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=IMG, help=f"output folder (default {IMG})")
    a = ap.parse_args(argv)
    matplotlib.use("Agg")
    a.out.mkdir(parents=True, exist_ok=True)
    actuator_figure(a.out / "actuator.png")
    rmse = episode_figure(a.out / "episode.png")
    print(f"wrote {a.out / 'actuator.png'} and {a.out / 'episode.png'} (episode settled RMSE {rmse:.4f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
