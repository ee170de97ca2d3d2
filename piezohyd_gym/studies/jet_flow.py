"""The valve's output maps against the gap (docs/design/jet-flow.md): figure, crossing table, step cost.

``python -m piezohyd_gym.studies.jet_flow`` writes ``docs/img/jet_flow.png`` (the three maps of
:data:`~piezohyd_gym.physics.choices.VALVE_OUTPUT` against the gap at supply pressures
0.2-1.2 MPa) and ``results/jet_flow.md`` (where each reaches 0.5 and 0.9; with ``--cost``
the env's step time per map), and prints the tables.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from piezohyd_gym.physics import valve as V
from piezohyd_gym.physics.choices import VALVE_OUTPUT

__all__ = [
    "SUPPLIES_PA",
    "LEVELS",
    "curves",
    "crossings",
    "crossing_table",
    "deviation_table",
    "figure",
    "step_cost",
    "map_cost",
    "controller_table",
    "main",
]

#: [Pa] supply pressures of the figure and the table (model datum; 0 = the lab, the incompressible limit)
SUPPLIES_PA = (0.0, 50e3, 100e3, 200e3, 300e3, 400e3, 690e3, 1.2e6)
#: output levels of the table
LEVELS = (0.5, 0.9)
ROOT = Path(__file__).resolve().parents[2]


def curves(supplies_pa=SUPPLIES_PA, n: int = 401, jet_diameter_m: float = V.DEFAULT_JET_DIAMETER_M):
    """``(gap [m] (n,), {kind: (len(supplies), n)})``: each map at each supply pressure, gap 0 .. 0.3 d."""
    g = np.linspace(0.0, 0.3 * jet_diameter_m, n)
    out = {}
    for kind in VALVE_OUTPUT.values:
        m = V.ValveOutput(kind, jet_diameter_m)
        out[kind] = np.array([m.opening(-g, 0.0, np.full(n, p)) for p in supplies_pa])
    return g, out


def crossings(supplies_pa=SUPPLIES_PA, levels=LEVELS, jet_diameter_m: float = V.DEFAULT_JET_DIAMETER_M):
    """``{(kind, supply): gap [m] at each level}`` by the maps' inverses (:meth:`ValveOutput.gap`)."""
    res = {}
    for kind in VALVE_OUTPUT.values:
        m = V.ValveOutput(kind, jet_diameter_m)
        for p in supplies_pa:
            res[kind, p] = np.array([float(m.gap(y, p)) for y in levels])
    return res


def crossing_table(supplies_pa=SUPPLIES_PA, levels=LEVELS, jet_diameter_m: float = V.DEFAULT_JET_DIAMETER_M) -> str:
    """Markdown: the gap [um] (and ``o = 4 g / d``) at which each map reaches each level."""
    res = crossings(supplies_pa, levels, jet_diameter_m)
    head = "| map | P0 [kPa] | " + " | ".join(f"gap at {y} [um] (o)" for y in levels) + " |"
    rows = [head, "|---|---:|" + "---:|" * len(levels)]
    for kind in VALVE_OUTPUT.values:
        for p in supplies_pa if kind == "mass_flow" else supplies_pa[:1]:
            cells = " | ".join(f"{1e6 * g:.2f} ({4 * g / jet_diameter_m:.3f})" for g in res[kind, p])
            rows.append(f"| `{kind}` | {'any' if kind != 'mass_flow' else f'{p / 1e3:.0f}'} | {cells} |")
    return "\n".join(rows)


def deviation_table(supplies_pa=SUPPLIES_PA) -> str:
    """Markdown: the largest difference over the band of the mass-flow map at each supply
    pressure from the flow-area map and from the mass-flow map at the highest supply pressure."""
    g, out = curves(supplies_pa, n=2001)
    band = g <= 0.25 * V.DEFAULT_JET_DIAMETER_M
    mf, fa = out["mass_flow"][:, band], out["flow_area"][0, band]
    top = supplies_pa[-1]
    rows = [
        f"| P0 [kPa] | max abs(mass_flow - flow_area) | max abs(mass_flow - mass_flow at {top / 1e3:.0f} kPa) |",
        "|---:|---:|---:|",
    ]
    for i, p in enumerate(supplies_pa):
        rows.append(f"| {p / 1e3:.0f} | {np.abs(mf[i] - fa).max():.2e} | {np.abs(mf[i] - mf[-1]).max():.2e} |")
    return "\n".join(rows)


def figure(path: Path, supplies_pa=SUPPLIES_PA) -> None:
    """The three maps against the gap (mass flow at each supply pressure)."""
    import matplotlib.pyplot as plt

    d = V.DEFAULT_JET_DIAMETER_M
    g, out = curves(supplies_pa)
    fig, ax = plt.subplots(figsize=(7.0, 4.4))
    um = 1e6 * g
    ax.plot(um, out["geometric"][0], "k-", lw=1.6, label="geometric, clip(4g/d)")
    ax.plot(um, out["flow_area"][0], "b-", lw=1.6, label="flow_area (series pair)")
    cmap = plt.get_cmap("autumn")
    shown = [i for i, p in enumerate(supplies_pa) if p > 0.0]
    for j, i in enumerate(shown):
        p = supplies_pa[i]
        style = "--" if p >= 200e3 else ":"
        label = f"mass_flow, P0 = {p / 1e3:.0f} kPa"
        ax.plot(um, out["mass_flow"][i], style, color=cmap(j / len(shown)), lw=1.2, label=label)
    ax.axvline(1e6 * d / 4, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("gap g [um] (d = 400 um: the band ends at g = d/4 = 100 um)")
    ax.set_ylabel("normalised output")
    ax.set_ylim(-0.02, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("valve_output maps (mass_flow at P0 = 0 is flow_area)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def step_cost(n_envs=(1, 1024), steps: int = 200, repeats: int = 3, fused: bool = True) -> dict:
    """``{(kind, n): us per env step}`` (min over ``repeats``): each row held in the band by a
    proportional loop on the observed output (so that the maps are evaluated inside it)."""
    from piezohyd_gym.envs import functional as F
    from piezohyd_gym.envs.compiled import stepper as S
    from piezohyd_gym.envs.config import EnvConfig

    res = {}
    for kind in VALVE_OUTPUT.values:
        for n in n_envs:
            p = F.make_params(EnvConfig(valve_output=kind, ambient_pressure=400e3, max_episode_steps=10**6), n)
            s0 = F.initial([np.random.default_rng(i) for i in range(n)], p)
            st = S.FusedStepper(p) if fused else S.FunctionalStepper(p)
            best = np.inf
            for _ in range(repeats):
                st.load(s0)
                obs = np.ones((n, p.low.size), np.float32)
                for _ in range(200):  # into the band
                    obs = st.step(np.clip(2.0 * (obs[:, 1] - 0.5), -1, 1))[0]
                t = time.perf_counter()
                for _ in range(steps):
                    obs = st.step(np.clip(2.0 * (obs[:, 1] - 0.5), -1, 1))[0]
                best = min(best, (time.perf_counter() - t) / steps)
            res[kind, n] = 1e6 * best
    return res


def map_cost(n_rows: int = 200_000, repeats: int = 5) -> dict:
    """``{name: ns per row}``: the fused kernel's maps (numba, one row at a time, in the band)
    and the NumPy maps (per call of 1 and 1024 rows, in us), min over ``repeats``."""
    from numba import njit

    from piezohyd_gym.envs.compiled import kernels as K

    k = V.flow_constants(np.array([400e3]))
    args = (k.q[0], k.b7[0], k.pcq[0], k.yref[0])

    @njit
    def loop_mass(os, q, b7, pcq, yref):
        acc = 0.0
        for o in os:
            acc += K._mass_flow(o, q, b7, pcq, False, yref)
        return acc

    @njit
    def loop_area(os):
        acc = 0.0
        for o in os:
            acc += K._flow_area(o)
        return acc

    os = np.random.default_rng(0).uniform(0.01, 0.99, n_rows)
    loop_mass(os[:4], *args)
    loop_area(os[:4])

    def best(f, *a, n=1):
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                f(*a)
            t.append((time.perf_counter() - t0) / n)
        return min(t)

    res = {
        "kernel mass_flow [ns/row]": 1e9 * best(loop_mass, os, *args) / n_rows,
        "kernel flow_area [ns/row]": 1e9 * best(loop_area, os) / n_rows,
    }
    g = os * V.DEFAULT_JET_DIAMETER_M / 4
    for n in (1, 1024):
        c = V.flow_constants(np.full(n, 400e3))
        res[f"numpy mass_flow_output, {n} rows [us/call]"] = 1e6 * best(
            lambda: V.mass_flow_output(g[:n], constants=c), n=20
        )
        res[f"numpy flow_area_output, {n} rows [us/call]"] = 1e6 * best(lambda: V.flow_area_output(g[:n]), n=20)
    return res


def controller_table(steps: int = 150, n: int = 2, seed: int = 5000) -> str:
    """Markdown: RMSE of the tracked output of FF+PI, inverse FF + DOB and the oracle (H = 15,
    2 iterations) per map, on ``n`` episodes of ``steps`` steps (~2 min)."""
    from piezohyd_gym.agents.controllers import FeedforwardPI, InverseFeedforwardDOB
    from piezohyd_gym.agents.controllers.oracle import OracleMPC
    from piezohyd_gym.agents.evaluation.rollout import make_eval_env, rollout

    rows = ["| `valve_output` | FF+PI | inverse FF + DOB | oracle (H = 15, 2 iterations) |", "|---|---:|---:|---:|"]
    for kind in VALVE_OUTPUT.values:
        env = make_eval_env(n, {"max_episode_steps": steps, "valve_output": kind})
        cfg = env.unwrapped.config
        pi = rollout(FeedforwardPI.from_env_config(cfg), n, seed, env=env).rmse()
        dob = rollout(InverseFeedforwardDOB.from_env_config(cfg), n, seed, env=env).rmse()
        orc = rollout(OracleMPC(env, horizon=15, iterations=2), n, seed, env=env).rmse()
        rows.append(f"| `{kind}` | {pi:.3f} | {dob:.3f} | {orc:.3f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--img", type=Path, default=ROOT / "docs" / "img" / "jet_flow.png")
    ap.add_argument("--table", type=Path, default=ROOT / "results" / "jet_flow.md")
    ap.add_argument("--cost", action="store_true", help="also time the maps themselves (seconds)")
    ap.add_argument("--controllers", action="store_true", help="also the controllers' RMSE per map (~2 min)")
    ap.add_argument("--step-cost", action="store_true", help="also time the env step per map (~10 min)")
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    a.img.parent.mkdir(parents=True, exist_ok=True)
    figure(a.img)
    flags = "".join(f" --{k.replace('_', '-')}" for k in ("cost", "controllers", "step_cost") if getattr(a, k))
    command = f"python -m piezohyd_gym.studies.jet_flow{flags}"  # the command that wrote this table
    text = ["# valve_output maps: where each reaches 0.5 and 0.9", "", f"`{command}`", ""]
    text.append(crossing_table())
    text += ["", deviation_table()]
    if a.cost:
        text += ["", "Cost of the maps (P0 = 400 kPa, gaps in the band):", "", "| what | time |", "|---|---:|"]
        text += [f"| {k} | {v:.1f} |" for k, v in map_cost().items()]
    if a.controllers:
        text += ["", "Controllers, 2 episodes x 150 steps (seeds 5000-5001):", "", controller_table()]
    if a.step_cost:
        text += ["", "Env step [us] (min of 3 x 200 steps, rows held in the band, P0 = 400 kPa):", ""]
        text += ["| map | path | N = 1 | N = 1024 (per step) |", "|---|---|---:|---:|"]
        for fused in (True, False):
            c = step_cost(fused=fused, n_envs=(1, 1024) if fused else (1,))
            for kind in VALVE_OUTPUT.values:
                big = f"{c[kind, 1024]:.0f}" if (kind, 1024) in c else "-"
                text.append(f"| `{kind}` | {'fused' if fused else 'functional'} | {c[kind, 1]:.1f} | {big} |")
    a.table.parent.mkdir(parents=True, exist_ok=True)
    a.table.write_text("\n".join(text) + "\n", encoding="utf-8")
    print("\n".join(text))
    print(f"wrote {a.img} and {a.table}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
