"""rl-baselines3-zoo reads the shipped configs as they are: its own ``train`` and ``enjoy``
on ``PiezoHydraulic-v0`` with the installed ``configs/ppo.yml``.

rl_zoo3 is in the ``[dev]`` extra; without it the file is skipped, with the reason.
"""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rl_zoo3", reason="rl_zoo3 (the [dev] extra: pip install -e '.[dev]') is not installed")

import yaml  # noqa: E402

from piezohyd_gym.package_data import shipped_config  # noqa: E402
from piezohyd_gym.wrappers import AbsoluteVoltage  # noqa: E402

EPISODE = 200  # --env-kwargs max_episode_steps: Gymnasium's TimeLimit at 200 steps


def _zoo(module: str, *args: str, cwd) -> str:
    cmd = [
        sys.executable,
        "-m",
        f"rl_zoo3.{module}",
        "--algo",
        "ppo",
        "--env",
        "PiezoHydraulic-v0",
        "--gym-packages",
        "piezohyd_gym",
        "--num-threads",
        "1",
        *args,
    ]
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, f"{' '.join(cmd)}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


@pytest.mark.slow
def test_rl_zoo3_trains_with_the_shipped_config_and_the_model_runs_wrapped(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    conf = shipped_config("ppo.yml")  # the installed package-data file
    _zoo(
        "train",
        "--conf-file",
        str(conf),
        "-n",
        "2048",
        "--seed",
        "0",
        "-f",
        "logs",
        "--eval-freq",
        "1024",
        "--eval-episodes",
        "1",
        "--verbose",
        "0",
        "--hyperparams",
        "n_envs:2",
        "n_steps:512",
        "batch_size:256",
        "n_epochs:1",
        "--env-kwargs",
        f"max_episode_steps:{EPISODE}",
        cwd=tmp_path,
    )
    run = tmp_path / "logs" / "ppo" / "PiezoHydraulic-v0_1"
    saved = yaml.load((run / "PiezoHydraulic-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(saved)["env_wrapper"] == "piezohyd_gym.wrappers.AbsoluteVoltage"
    assert (run / "evaluations.npz").exists()  # the zoo's own evaluation ran on the wrapped env

    # load what the zoo saved and step it on the env with the wrapper
    venv = DummyVecEnv([lambda: AbsoluteVoltage(gym.make("PiezoHydraulic-v0", max_episode_steps=EPISODE))])
    venv = VecNormalize.load(str(run / "PiezoHydraulic-v0" / "vecnormalize.pkl"), venv)
    venv.training, venv.norm_reward = False, False
    model = PPO.load(run / "PiezoHydraulic-v0.zip", device="cpu")
    assert model.num_timesteps >= 2048
    venv.seed(0)
    obs = venv.reset()
    v_prev, hits, rewards = 0.0, 0, []
    for t in range(EPISODE):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, infos = venv.step(action)
        rewards.append(venv.get_original_reward()[0])
        if done[0]:
            assert t == EPISODE - 1 and infos[0]["TimeLimit.truncated"]
            break
        v_cmd = 500.0 * (float(np.clip(action[0, 0], -1, 1)) + 1.0)  # the absolute command, 0-1000 V
        if abs(v_cmd - v_prev) < 99.0:  # reachable in one step: the env applied the command itself
            assert abs(infos[0]["voltage"] - v_cmd) < 1e-2, (t, infos[0]["voltage"], v_cmd)
            hits += 1
        v_prev = infos[0]["voltage"]
    assert done[0] and hits > 0
    assert np.isfinite(rewards).all() and all(-1.01 <= r <= 0 for r in rewards)

    # and the zoo's enjoy replays it (the README's command)
    out = _zoo(
        "enjoy",
        "-f",
        "logs",
        "--no-render",
        "-n",
        str(EPISODE),
        "--deterministic",
        "--env-kwargs",
        f"max_episode_steps:{EPISODE}",
        cwd=tmp_path,
    )
    assert f"Episode Length {EPISODE}" in out
