"""``piezohyd train --init-policy``: TD3 starting from a safe model file's actor (the RL
fine-tuning of the distilled student, agents/rl/finetune.py)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")

import torch  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from piezohyd_gym.agents.rl.models import load_sb3_controller  # noqa: E402
from piezohyd_gym.agents.rl.train import TrainArgs, train  # noqa: E402
from piezohyd_gym.errors import InputError  # noqa: E402

TD3_TINY = """\
PiezoHydraulic-v0:
  n_timesteps: 600
  policy: 'MlpPolicy'
  env_wrapper: {wrapper}
  n_envs: 2
  normalize: {normalize}
  env_kwargs: {{max_episode_steps: 100}}
  buffer_size: 5000
  learning_starts: {starts}
  batch_size: 32
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  learning_rate: !!float 1e-3
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[16, 16])"
"""
WRAPPER = "piezohyd_gym.wrappers.TrackingErrorFilter"
FROZEN_NORM = '"dict(norm_obs=True, norm_reward=False)"'


def _cfg(tmp_path: Path, name: str, wrapper=WRAPPER, normalize=FROZEN_NORM, starts=100, policy_kwargs=None) -> Path:
    p = tmp_path / f"{name}.yml"
    text = TD3_TINY.format(wrapper=wrapper, normalize=normalize, starts=starts)
    if policy_kwargs is not None:
        text = text.replace('"dict(net_arch=[16, 16])"', f'"{policy_kwargs}"')
    p.write_text(text, encoding="utf-8")
    return p


def _args(tmp_path: Path, cfg: Path, name: str, **kw) -> TrainArgs:
    return TrainArgs(
        **{
            "algo": "td3",
            "seed": 5,
            "config": cfg,
            "eval_freq": 0,
            "checkpoint_freq": 0,
            "log_dir": tmp_path / f"run_{name}",
            "model_out": tmp_path / "models" / f"td3_{name}.zip",
            "curve_out": tmp_path / "curves" / f"td3_{name}.csv",
            "progress_bar": False,
            **kw,
        }
    )


@pytest.fixture(scope="module")
def student(tmp_path_factory):
    """A small trained TD3 with normalized observations: the file a fine-tuning starts from."""
    tmp = tmp_path_factory.mktemp("student")
    a = _args(tmp, _cfg(tmp, "student", normalize='"dict(norm_obs=True, norm_reward=True)"'), "student")
    train(a)
    return a.model_out.with_suffix(".safetensors")


class _CriticAtStart(BaseCallback):
    def _on_training_start(self) -> None:
        self.weight = self.model.critic.qf0[0].weight.detach().clone()

    def _on_step(self) -> bool:
        return True


def _actor(model_or_policy) -> dict:
    policy = getattr(model_or_policy, "policy", model_or_policy)
    return {k: v.detach().clone() for k, v in policy.actor.state_dict().items()}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_the_actor_starts_as_the_file_and_is_held_while_the_critic_learns(tmp_path, student):
    src = load_sb3_controller(student)
    a = _args(tmp_path, _cfg(tmp_path, "ft", starts=0), "ft", init_policy=student, actor_warmup_steps=10_000)
    first = _CriticAtStart()
    res = train(a, extra_callbacks=[first])
    assert _same(_actor(res.model), _actor(src.model))
    # the target actor too, but for the rounding of its Polyak averages of equal weights
    target = res.model.policy.actor_target.state_dict()
    assert all(torch.allclose(target[k], v, rtol=0, atol=1e-6) for k, v in _actor(src.model).items())
    # the critic did learn meanwhile (from its weights when the training started)
    assert not torch.equal(res.model.critic.qf0[0].weight, first.weight)
    # the file's observation statistics, held fixed through the training
    vn = res.model.get_vec_normalize_env()
    assert (
        np.array_equal(vn.obs_rms.mean, src.vecnormalize.obs_rms.mean)
        and vn.obs_rms.count == src.vecnormalize.obs_rms.count
    )
    meta = load_sb3_controller(a.model_out).metadata
    assert meta["init_policy"]["file"] == student.name and meta["init_policy"]["actor_warmup_steps"] == 10_000
    assert len(meta["init_policy"]["sha256"]) == 64


def test_after_its_warmup_the_actor_trains(tmp_path, student):
    src = load_sb3_controller(student)
    a = _args(tmp_path, _cfg(tmp_path, "ft2", starts=0), "ft2", init_policy=student, actor_warmup_steps=200)
    res = train(a)
    assert not _same(_actor(res.model), _actor(src.model))
    assert all(p.requires_grad for p in res.model.actor.parameters())


def test_the_anchor_makes_the_actor_loss_td3_bc(student):
    """q1_forward becomes lambda Q1 - |a - pi_0(s)|^2, lambda = alpha / mean |Q1|: TD3's actor loss
    -mean(q1_forward(s, pi(s))) is then TD3+BC's, with the file's actor for the data's actions."""
    from stable_baselines3 import TD3

    from piezohyd_gym.agents.rl.finetune import anchor_actor

    src = load_sb3_controller(student).model
    model = TD3("MlpPolicy", _env_like(src), policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    plain_q1 = model.critic.q1_forward
    anchor_actor(model, student, alpha=2.5)
    obs = torch.as_tensor(
        np.random.default_rng(0).normal(size=(64, src.observation_space.shape[0])), dtype=torch.float32
    )
    with torch.no_grad():
        a0 = src.actor(obs)
        for actions in (a0, torch.zeros_like(a0), a0 + 0.3):
            q = plain_q1(obs, actions)
            want = 2.5 / q.abs().mean() * q - ((actions - a0) ** 2).sum(dim=1, keepdim=True)
            assert torch.allclose(model.critic.q1_forward(obs, actions), want, rtol=1e-6, atol=1e-7)
    with pytest.raises(InputError, match="--anchor-alpha must be > 0, got 0.0"):
        anchor_actor(model, student, alpha=0.0)


def _env_like(policy):
    import gymnasium as gym

    class Box(gym.Env):
        observation_space, action_space = policy.observation_space, policy.action_space

    return Box()


def test_an_anchored_actor_stays_nearer_its_start(tmp_path, student):
    src = load_sb3_controller(student).model
    obs = torch.as_tensor(
        np.random.default_rng(1).normal(size=(256, src.observation_space.shape[0])), dtype=torch.float32
    )
    moved = {}
    for alpha in (0.0, 0.01):
        a = _args(tmp_path, _cfg(tmp_path, f"a{alpha}", starts=0), f"a{alpha}", init_policy=student, anchor_alpha=alpha)
        res = train(a)
        with torch.no_grad():
            moved[alpha] = float((res.model.actor(obs) - src.actor(obs)).abs().mean())
        assert load_sb3_controller(a.model_out).metadata["init_policy"]["anchor_alpha"] == alpha
    assert 0 < moved[0.01] < 0.5 * moved[0.0], moved


def test_a_resumed_fine_tuning_must_start_from_the_same_file(tmp_path, student):
    """The checkpoint records the file's SHA-256; another file under the same run is refused
    (the actor in the checkpoint and the anchor would come from different students)."""
    import shutil

    cfg = _cfg(tmp_path, "ft", starts=0)
    mine = shutil.copy(student, tmp_path / "student.safetensors")
    a = _args(tmp_path, cfg, "ft", init_policy=mine, anchor_alpha=1.0, checkpoint_freq=200, total_timesteps=400)
    train(a)
    moved = shutil.copy(mine, tmp_path / "moved.safetensors")  # the same content under another name: resumes
    again = train(dataclasses.replace(a, init_policy=moved, total_timesteps=600))
    assert again.resumed_from == 400 and again.num_timesteps == 600
    other = _args(
        tmp_path, _cfg(tmp_path, "other", normalize='"dict(norm_obs=True, norm_reward=True)"'), "other", seed=6
    )
    train(other)  # another student (seed 6; the same seed would train the very same bytes)
    shutil.copy(other.model_out.with_suffix(".safetensors"), mine)
    with pytest.raises(InputError, match="a run that started from 'moved.safetensors' with another content"):
        train(dataclasses.replace(a, total_timesteps=800))
    shutil.copy(student, mine)  # the same content again (the checkpoint names moved.safetensors), other flags
    for change, message in [
        ({"anchor_alpha": 2.0}, "anchor_alpha 1.0 there, 2.0 here"),
        (
            {"init_policy": None, "anchor_alpha": 0.0},
            "started from --init-policy 'moved.safetensors'; this one is without --init-policy",
        ),
    ]:
        with pytest.raises(InputError, match=re.escape(message)):
            train(dataclasses.replace(a, total_timesteps=800, **change))


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(algo="sac"), "--init-policy starts a TD3 actor, not SAC"),
        (
            dict(wrapper="piezohyd_gym.wrappers.AbsoluteVoltage"),
            "its env_wrapper 'piezohyd_gym.wrappers.TrackingErrorFilter' differs from the config's 'piezohyd_gym.wrappers.AbsoluteVoltage'",
        ),
        (
            dict(normalize='"dict(norm_obs=True, norm_reward=True)"'),
            'the config must set normalize: "dict(norm_obs=True, norm_reward=False)"',
        ),
        (dict(normalize="false"), 'the config must set normalize: "dict(norm_obs=True, norm_reward=False)"'),
        (dict(init_policy="missing.safetensors"), "--init-policy missing.safetensors: no such model file"),
        (dict(init_policy=None), "--actor-warmup-steps acts on a given actor: it needs --init-policy"),
        (dict(anchor_alpha=-1.0), "TrainArgs.anchor_alpha must be a finite number >= 0, got -1.0"),
        (
            dict(policy_kwargs="dict(net_arch=[16, 16], activation_fn=nn.Tanh)"),
            "its actor's {'net_arch': [16, 16], 'activation_fn': 'ReLU'} differs from the config's policy_kwargs "
            "{'net_arch': [16, 16], 'activation_fn': 'Tanh'}",
        ),
    ],
)
def test_a_start_that_does_not_fit_is_refused_by_name(tmp_path, student, change, message):
    cfg_kw = {k: change.pop(k) for k in ("wrapper", "normalize", "policy_kwargs") if k in change}
    kw = {"init_policy": student, "actor_warmup_steps": 10, **change}
    with pytest.raises(InputError) as e:
        train(_args(tmp_path, _cfg(tmp_path, "bad", **cfg_kw), "bad", **kw))
    assert message in str(e.value)
    assert not (tmp_path / "models" / "td3_bad.zip").exists()


# ------------------------------------------------ one student per seed: train --seeds, tune --trial-seeds
@pytest.fixture(scope="module")
def students(tmp_path_factory):
    """Students of seeds 0 and 1 (``student_s{seed}.safetensors``), different bytes each."""
    tmp = tmp_path_factory.mktemp("students")
    cfg = _cfg(tmp, "student", normalize='"dict(norm_obs=True, norm_reward=True)"')
    for s in (0, 1):
        a = _args(tmp, cfg, f"s{s}", seed=s, total_timesteps=300)
        train(a)
        a.model_out.with_suffix(".safetensors").rename(tmp / f"student_s{s}.safetensors")
    return tmp / "student_s{seed}.safetensors"


def _sha(path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_init_policy_names_each_seeds_own_file(tmp_path, students):
    a = _args(tmp_path, _cfg(tmp_path, "ft"), "ft", seed=1, init_policy=students)
    assert a.resolved().init_policy == students.parent / "student_s1.safetensors"
    with pytest.raises(InputError) as e:
        dataclasses.replace(a, seed=2).resolved()
    assert str(e.value) == f"--init-policy {students.parent / 'student_s2.safetensors'}: no such model file"


def _tune_spec(tmp_path: Path, students, **kw):
    from piezohyd_gym.agents.hpo.tune import TuneSpec

    (tmp_path / "search.yml").write_text(
        f"base: {_cfg(tmp_path, 'base', starts=0)}\nn_timesteps: 256\n"
        "search:\n  learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}\n",
        encoding="utf-8",
    )
    spec = dict(
        algo="td3",
        n_trials=1,
        search=tmp_path / "search.yml",
        storage=f"sqlite:///{tmp_path / 'study.db'}",
        study_name="ft",
        n_evaluations=1,
        n_eval_episodes=2,
        trial_seeds=2,
        pruner="none",
        env_kwargs={"max_episode_steps": 150},  # 50 settled steps to score
        init_policy=students,
        actor_warmup_steps=64,
        anchor_alpha=2.5,
        results=tmp_path / "results",
        runs=tmp_path / "runs",
        progress=False,
    )
    return TuneSpec(**{**spec, **kw})


def test_a_tune_trial_fine_tunes_each_trial_seed_from_its_own_student(tmp_path, students):
    pytest.importorskip("optuna")
    from piezohyd_gym.agents.hpo import tune as hpo

    out = hpo.tune(_tune_spec(tmp_path, students))
    assert out["counts"]["COMPLETE"] == 1
    wanted = [_sha(str(students).replace("{seed}", str(s))) for s in (0, 1)]
    assert wanted[0] != wanted[1]
    for s in (0, 1):
        meta = load_sb3_controller(tmp_path / "runs" / "trial_0000" / f"seed_{s}" / f"td3_trial_0000_s{s}.zip").metadata
        assert meta["init_policy"] == {
            "file": f"student_s{s}.safetensors",
            "sha256": wanted[s],
            "actor_warmup_steps": 64,
            "anchor_alpha": 2.5,
        }
    import optuna

    study = optuna.load_study(study_name="ft", storage=f"sqlite:///{tmp_path / 'study.db'}")
    assert study.user_attrs["init_policy"] == {"sha256": wanted, "actor_warmup_steps": 64, "anchor_alpha": 2.5}
    best = out["files"]["best"].read_text(encoding="utf-8")
    assert f"--init-policy {students} --actor-warmup-steps 64 --anchor-alpha 2.5 --seeds 0-1" in best.replace("'", "")
    # the same study with another start is refused by name: another anchor, another student's bytes
    with pytest.raises(InputError, match=r"study 'ft' was created with another init_policy"):
        hpo.tune(_tune_spec(tmp_path, students, anchor_alpha=1.0, n_trials=2))
    import shutil

    mine = tmp_path / "mine"
    mine.mkdir()
    shutil.copy(str(students).format(seed=0), mine / "student_s0.safetensors")
    shutil.copy(str(students).format(seed=0), mine / "student_s1.safetensors")  # seed 0's bytes as seed 1's
    with pytest.raises(InputError, match=r"study 'ft' was created with another init_policy"):
        hpo.tune(_tune_spec(tmp_path, mine / "student_s{seed}.safetensors", n_trials=2))
    assert len(study.get_trials()) == 1


def test_tune_refuses_a_student_that_does_not_fit_before_any_trial(tmp_path, students):
    pytest.importorskip("optuna")
    from piezohyd_gym.agents.hpo import tune as hpo

    other = tmp_path / "other"
    other.mkdir()
    cfg = _cfg(other, "abs", wrapper="piezohyd_gym.wrappers.AbsoluteVoltage")
    for s in (0, 1):
        a = _args(other, cfg, f"s{s}", seed=s, total_timesteps=200)
        train(a)
        a.model_out.with_suffix(".safetensors").rename(other / f"student_s{s}.safetensors")
    with pytest.raises(InputError) as e:
        hpo.tune(_tune_spec(tmp_path, other / "student_s{seed}.safetensors"))
    assert "its env_wrapper 'piezohyd_gym.wrappers.AbsoluteVoltage' differs from the config's" in str(e.value)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(trial_seeds=3), "--init-policy {dir}/student_s2.safetensors: no such model file"),
        (dict(init_policy=None), "--actor-warmup-steps acts on a given actor: it needs --init-policy"),
        (dict(algo="sac"), "--init-policy starts a TD3 actor, not SAC"),
    ],
)
def test_tune_checks_every_trial_seeds_start_before_a_trial(tmp_path, students, change, message):
    with pytest.raises(InputError) as e:
        _tune_spec(tmp_path, students, **change).resolved()
    assert str(e.value) == message.format(dir=students.parent)


def test_train_seeds_checks_each_seeds_student_and_names_its_study_by_them(tmp_path, students):
    from piezohyd_gym.agents.hpo.seeds import SeedsSpec

    t = _args(tmp_path, _cfg(tmp_path, "ft"), "ft", init_policy=students, actor_warmup_steps=10)
    t = dataclasses.replace(t, log_dir=None, model_out=None, curve_out=None)
    one = SeedsSpec(train=t, seeds=[1]).resolved()  # seed 0's file is not asked for
    both = SeedsSpec(train=t, seeds=[0, 1]).resolved()
    plain = SeedsSpec(train=dataclasses.replace(t, init_policy=None, actor_warmup_steps=0), seeds=[0, 1]).resolved()
    alpha = SeedsSpec(train=dataclasses.replace(t, anchor_alpha=1.0), seeds=[0, 1]).resolved()
    assert len({one.study_name, both.study_name, plain.study_name, alpha.study_name}) == 4
    import shutil

    mine = tmp_path / "mine"  # the same bytes elsewhere: the same study; other bytes for seed 1: another
    mine.mkdir()
    for s in (0, 1):
        shutil.copy(str(students).format(seed=s), mine / f"student_s{s}.safetensors")
    moved = dataclasses.replace(t, init_policy=mine / "student_s{seed}.safetensors")
    assert SeedsSpec(train=moved, seeds=[0, 1]).resolved().study_name == both.study_name
    shutil.copy(mine / "student_s0.safetensors", mine / "student_s1.safetensors")
    assert SeedsSpec(train=moved, seeds=[0, 1]).resolved().study_name != both.study_name
    with pytest.raises(InputError, match=re.escape(f"--init-policy {students.parent / 'student_s2.safetensors'}")):
        SeedsSpec(train=t, seeds=[0, 2]).resolved()
