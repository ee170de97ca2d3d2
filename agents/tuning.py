"""Tuning of the classical controllers' gains (``python -m piezohyd_gym.agents.tuning``).

Kept out of :mod:`~piezohyd_gym.agents.controllers` so that the controllers do not import
the rollout machinery (which imports the controller protocol): no import circle.
"""

from __future__ import annotations

import numpy as np

from piezohyd_gym.envs.config import EnvConfig

from .controllers import NOMINAL_AMBIENT_PA, FeedforwardPI, LinearFeedforward
from .rollout import rollout

__all__ = ["tune_pi"]


def tune_pi(kp_grid=(0.1, 0.2, 0.4, 0.6), fi_grid=(1000.0, 2000.0, 4000.0), n_episodes: int = 8, steps: int = 500,
            seed: int = 0):
    """Grid-search the PI gains on the nominal plant (207 kPa); returns ({(kp, f_i): rmse}, best).

    Tuning episodes use seeds ``seed..seed+n-1``, disjoint from the benchmark's (10 000+).
    """
    env_kwargs = {"ambient_pressure": NOMINAL_AMBIENT_PA, "max_episode_steps": steps}
    cfg = EnvConfig.from_kwargs(env_kwargs)
    out = {}
    for kp in kp_grid:
        for fi in fi_grid:
            ro = rollout(FeedforwardPI(cfg, kp_loop=kp, f_integral_hz=fi), n_episodes, seed,
                         env_kwargs=env_kwargs, ambient=np.full(n_episodes, NOMINAL_AMBIENT_PA))
            out[(kp, fi)] = ro.rmse()
    best = min(out, key=out.get)
    return out, best


def main() -> None:
    """Print the feedforward design and the PI tuning grid."""
    cfg = EnvConfig()
    print(LinearFeedforward(cfg).design)
    table, best = tune_pi()
    for k, v in sorted(table.items()):
        print(f"kp_loop={k[0]:.2f} f_i={k[1]:5.0f} Hz  rmse={v:.4f}")
    print("best", best)


if __name__ == "__main__":
    main()
