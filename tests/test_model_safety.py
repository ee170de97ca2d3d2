"""Loading a model must not execute code: the safe model file, the trust flag, the payloads.

The three payloads of issue 23 -- a pickled object inside the SB3 zip's ``data``, a pickle
in ``*_vecnormalize.pkl``, a ``.json`` naming a module that runs code on import -- each
through :func:`load_sb3_controller` and through the benchmark's model-folder loading
(:func:`sb3_controllers`, what ``piezohyd benchmark --models`` uses): refused without trust
and the marker file absent; with trust the payload runs (that is what trust means).  Then the
safe format: the shipped models act bit for bit as their zips on observations of real
rollouts, a round trip of tiny PPO / SAC / TD3 models, bad files named, closed names refused.
"""

from __future__ import annotations

import base64
import json
import pathlib
import pickle
import re
import shutil
import sys
import uuid
import warnings
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")

import gymnasium as gym  # noqa: E402
from safetensors import safe_open  # noqa: E402
from safetensors.torch import load_file, save_file  # noqa: E402

import piezohyd_gym  # noqa: E402, F401
from piezohyd_gym.agents.benchmark.run import sb3_controllers  # noqa: E402
from piezohyd_gym.agents.evaluation.rollout import make_eval_env  # noqa: E402
from piezohyd_gym.agents.rl.models import convert_model, load_sb3_controller, model_files  # noqa: E402
from piezohyd_gym.agents.rl.policy_file import SPEC_KEY, export_policy, load_policy, policy_path  # noqa: E402
from piezohyd_gym.agents.rl.zoo_config import ALGOS, ENV_WRAPPERS, algo_class  # noqa: E402
from piezohyd_gym.errors import InputError, UntrustedModelError  # noqa: E402
from piezohyd_gym.package_data import shipped_models_dir  # noqa: E402

SHIPPED = sorted(p.stem for p in shipped_models_dir().glob("*.zip"))
UNPICKLING = "unpickling an SB3 zip"  # the trust warning


class _Touch:
    """Unpickles as ``pathlib.Path.touch(marker)``: the stand-in for any code a pickle can run."""

    def __init__(self, marker: pathlib.Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def _copy_model(name: str, dest: pathlib.Path, safe: bool = False) -> pathlib.Path:
    """The shipped model ``name`` (zip, pickle, json; and its safe file if ``safe``) copied into ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    src = shipped_models_dir()
    for f in (f"{name}.zip", f"{name}_vecnormalize.pkl", f"{name}.json") + ((f"{name}.safetensors",) if safe else ()):
        shutil.copy(src / f, dest / f)
    return dest / f"{name}.zip"


def _poison_zip(zpath: pathlib.Path, marker: pathlib.Path) -> None:
    """Add to the zip's ``data`` an entry SB3 deserializes with cloudpickle on load."""
    with zipfile.ZipFile(zpath) as z:
        items = {n: z.read(n) for n in z.namelist()}
    data = json.loads(items["data"])
    data["payload"] = {":type:": "<class 'x'>", ":serialized:": base64.b64encode(pickle.dumps(_Touch(marker))).decode()}
    items["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(zpath, "w") as z:
        for n, b in items.items():
            z.writestr(n, b)


@pytest.fixture
def evil_module(tmp_path, monkeypatch):
    """A module on sys.path whose import creates a marker file; yields (dotted wrapper name, marker)."""
    name = f"evil_{uuid.uuid4().hex[:8]}"
    marker = tmp_path / f"{name}.imported"
    (tmp_path / "mods").mkdir()
    (tmp_path / "mods" / f"{name}.py").write_text(
        f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n\n"
        "class Wrapper:\n    vector_wrapper = staticmethod(lambda env: env)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path / "mods"))
    yield f"{name}.Wrapper", marker
    sys.modules.pop(name, None)


def _load_file(path: pathlib.Path, trust: bool):
    return load_sb3_controller(path, trust=trust)


def _load_folder(path: pathlib.Path, trust: bool):
    return sb3_controllers(path.parent, {}, trust=trust)[path.stem]


LOADERS = pytest.mark.parametrize("load", [_load_file, _load_folder], ids=["load_sb3_controller", "sb3_controllers"])


# ---------------------------------------------------------------------------- payloads
@LOADERS
def test_a_payload_in_the_zip_runs_only_with_trust(tmp_path, load):
    marker = tmp_path / "zip.ran"
    zpath = _copy_model("ppo_s0", tmp_path / "m")
    _poison_zip(zpath, marker)
    with pytest.raises(UntrustedModelError, match=re.escape(f"{zpath}: an SB3 zip") + ".*--trust-models"):
        load(zpath, trust=False)
    assert not marker.exists()
    with pytest.warns(UserWarning, match=re.escape(f"{zpath}: {UNPICKLING}")):
        load(zpath, trust=True)
    assert marker.exists()


@LOADERS
def test_a_payload_in_the_vecnormalize_pickle_runs_only_with_trust(tmp_path, load):
    marker = tmp_path / "pkl.ran"
    zpath = _copy_model("ppo_s0", tmp_path / "m")
    vpath = zpath.with_name("ppo_s0_vecnormalize.pkl")
    vpath.write_bytes(pickle.dumps(_Touch(marker)))
    with pytest.raises(UntrustedModelError, match=re.escape(str(zpath))):
        load(zpath, trust=False)
    assert not marker.exists()
    with (
        pytest.warns(UserWarning, match=UNPICKLING),
        pytest.raises(InputError, match=re.escape(f"{vpath}: holds a NoneType, not VecNormalize statistics")),
    ):
        load(zpath, trust=True)
    assert marker.exists()


@LOADERS
def test_a_json_naming_a_module_is_refused_without_importing_it(tmp_path, load, evil_module):
    name, marker = evil_module
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    jpath = zpath.with_suffix(".json")
    jpath.write_text(json.dumps(dict(json.loads(jpath.read_text()), env_wrapper=name)))
    # next to the safe file: the json's name is checked against the package's wrappers, not imported
    with pytest.raises(UntrustedModelError, match=re.escape(f"{jpath}: env_wrapper: {name!r} is not one of")):
        load(zpath, trust=False)
    assert not marker.exists() and name.split(".")[0] not in sys.modules
    # a plain zip: refused as a zip; with trust the json's module is imported, as today
    policy_path(zpath).unlink()
    with pytest.raises(UntrustedModelError, match=re.escape(f"{zpath}: an SB3 zip")):
        load(zpath, trust=False)
    assert not marker.exists()
    with pytest.warns(UserWarning, match=UNPICKLING):
        load(zpath, trust=True)
    assert marker.exists()


@LOADERS
@pytest.mark.filterwarnings("ignore::piezohyd_gym.agents.benchmark.run.ModelEnvWarning")  # no .json: no env record
def test_a_safe_file_naming_a_module_is_refused_without_importing_it(tmp_path, load, evil_module):
    name, marker = evil_module
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    zpath.with_suffix(".json").unlink()
    safe = policy_path(zpath)
    _rewrite_spec(safe, env_wrapper=[ENV_WRAPPERS[0], name])
    with pytest.raises(UntrustedModelError, match=re.escape(f"{safe}: env_wrapper: {name!r} is not one of")):
        load(zpath, trust=False)
    assert not marker.exists()
    load(zpath, trust=True)
    assert marker.exists()


@LOADERS
def test_the_safe_file_is_loaded_and_the_zip_and_pickle_are_not_opened(tmp_path, load):
    marker = tmp_path / "ran"
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    _poison_zip(zpath, marker)
    zpath.with_name("ppo_s0_vecnormalize.pkl").write_bytes(pickle.dumps(_Touch(marker)))
    ctrl = load(zpath, trust=False)
    assert ctrl.path == policy_path(zpath) and ctrl.algo == "ppo" and ctrl.vecnormalize is not None
    assert not marker.exists()


def test_model_files_prefers_the_safe_file_per_model(tmp_path):
    d = tmp_path / "m"
    _copy_model("ppo_s0", d, safe=True)
    _copy_model("ppo_s1", d)
    assert [p.name for p in model_files(d)] == ["ppo_s0.safetensors", "ppo_s1.zip"]


# ------------------------------------------------------------ shipped models, bit for bit
def _rollout_observations(ctrl, env_kwargs: dict, n_envs: int = 8, steps: int = 40, seed: int = 10_000):
    env = ctrl.wrap_vector_env(make_eval_env(n_envs, env_kwargs))
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        out.append(obs)
        act, _ = ctrl.predict(obs, deterministic=True)
        obs, *_ = env.step(act)
    env.close()
    return np.concatenate(out)


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_safe_models_act_bit_for_bit_as_their_zips(tmp_path, name):
    """On 640 observations of real rollouts (the benchmark's env and the robust preset) plus
    the space's bounds, out-of-range values (the clip of the normalization) and random samples."""
    safe = load_sb3_controller(shipped_models_dir() / f"{name}.zip")
    assert safe.path == shipped_models_dir() / f"{name}.safetensors"
    with pytest.warns(UserWarning, match=UNPICKLING):
        old = load_sb3_controller(_copy_model(name, tmp_path), trust=True)
    assert safe.env_wrapper == old.env_wrapper and safe.metadata == old.metadata
    assert safe.model.observation_space == old.model.observation_space
    assert safe.model.action_space == old.model.action_space
    space = old.model.observation_space
    space.seed(1)
    obs = np.concatenate(
        [_rollout_observations(old, {}), _rollout_observations(old, {"randomize": "robust"})]
        + [space.low[None], space.high[None], 3 * space.low[None] - 1, 3 * space.high[None] + 1]
        + [np.stack([space.sample() for _ in range(64)])]
    )
    assert obs.shape[0] == 2 * 8 * 40 + 4 + 64
    assert np.array_equal(safe.vecnormalize.normalize_obs(obs), old.vecnormalize.normalize_obs(obs))
    a_safe, _ = safe.predict(obs)
    a_old, _ = old.predict(obs)
    assert a_safe.dtype == a_old.dtype and np.array_equal(a_safe, a_old)


def test_every_shipped_model_has_its_safe_file():
    assert SHIPPED and [p.name for p in model_files(shipped_models_dir())] == [f"{n}.safetensors" for n in SHIPPED]


# ------------------------------------------------------------------ tiny models, round trip
def _tiny(algo: str):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("PiezoHydraulic-v0", max_episode_steps=16)]))
    kw = {
        "ppo": dict(n_steps=32, batch_size=32, n_epochs=1, policy_kwargs=dict(net_arch=dict(pi=[8], vf=[8]))),
        "sac": dict(learning_starts=8, batch_size=8, policy_kwargs=dict(net_arch=[8], log_std_init=-1.5)),
        "td3": dict(learning_starts=8, batch_size=8, policy_kwargs=dict(net_arch=[8, 4])),
        "tqc": dict(learning_starts=8, batch_size=8, policy_kwargs=dict(net_arch=[8], n_quantiles=5, n_critics=2)),
        # an LSTM size other than the default 256: the file must carry it (sb3-contrib's
        # constructor parameters leave it out)
        "ppo_lstm": dict(
            n_steps=32, batch_size=32, n_epochs=1, policy_kwargs=dict(net_arch=[8], lstm_hidden_size=6, n_lstm_layers=2)
        ),
    }[algo]
    import torch

    kw["policy_kwargs"]["activation_fn"] = torch.nn.Tanh
    policy = "MlpLstmPolicy" if algo == "ppo_lstm" else "MlpPolicy"
    model = algo_class(algo)(policy, venv, seed=0, device="cpu", **kw)
    model.learn(32)
    return model, venv


@pytest.fixture(scope="module", params=ALGOS)
def tiny(request):
    return request.param, *_tiny(request.param)


def test_a_round_trip_predicts_bit_for_bit(tmp_path, tiny):
    from piezohyd_gym.agents.rl.models import NormalizedPolicy

    algo, model, venv = tiny
    path = export_policy(model, venv, ENV_WRAPPERS[0], tmp_path / f"{algo}_s0.safetensors")
    with safe_open(str(path), framework="np") as f:
        spec = json.loads(f.metadata()[SPEC_KEY])
        assert f.get_tensor("obs_rms.mean").dtype == np.float64
    assert spec["algo"] == algo and spec["policy_kwargs"]["activation_fn"] == "Tanh"
    assert spec["policy"] == ("MlpLstmPolicy" if algo == "ppo_lstm" else "MlpPolicy")
    loaded = load_policy(path)
    assert not loaded.policy.training and loaded.env_wrapper == ENV_WRAPPERS[0]
    ctrl = load_sb3_controller(path)
    ref = NormalizedPolicy(model, venv, env_wrapper=ENV_WRAPPERS[0])
    obs = _rollout_observations(ref, {"max_episode_steps": 30}, n_envs=4, steps=25)
    space = model.observation_space
    space.seed(0)
    obs = np.concatenate([obs, np.stack([space.sample() for _ in range(100)])])
    assert np.array_equal(ctrl.predict(obs)[0], ref.predict(obs)[0])
    assert np.array_equal(ctrl.vecnormalize.normalize_obs(obs), venv.normalize_obs(obs))


def test_a_recurrent_model_carries_its_memory_as_the_original_does(tmp_path):
    """RecurrentPPO through the safe file: over 12 steps of 3 episodes, with an episode start
    in the middle, the loaded policy's actions and LSTM states equal the model's bit for bit
    (and the memory matters: the same observation gives another action once it has a past)."""
    from piezohyd_gym.agents.rl.models import NormalizedPolicy

    model, venv = _tiny("ppo_lstm")
    ctrl = load_sb3_controller(export_policy(model, venv, None, tmp_path / "ppo_lstm_s0.safetensors"))
    assert ctrl.algo == "ppo_lstm" and ctrl.model.lstm_actor.hidden_size == 6 and ctrl.model.lstm_actor.num_layers == 2
    ref = NormalizedPolicy(model, venv)
    obs = _rollout_observations(ref, {"max_episode_steps": 30}, n_envs=3, steps=12).reshape(12, 3, -1)
    state_a = state_b = None
    actions = []
    for t in range(12):
        start = np.array([t == 0, t == 0, t in (0, 6)])
        a, state_a = ref.predict(obs[t], state=state_a, episode_start=start)
        b, state_b = ctrl.predict(obs[t], state=state_b, episode_start=start)
        assert np.array_equal(a, b) and all(np.array_equal(x, y) for x, y in zip(state_a, state_b, strict=True))
        actions.append(a)
    fresh, _ = ctrl.predict(obs[11], state=None, episode_start=np.ones(3, bool))
    assert not np.array_equal(fresh, actions[11])


def test_a_contrib_model_without_sb3_contrib_is_named(tmp_path, monkeypatch):
    model, _ = _tiny("tqc")
    path = export_policy(model, None, None, tmp_path / "tqc_s0.safetensors")
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # as if not installed: its import fails
    with pytest.raises(InputError) as e:
        load_sb3_controller(path)
    assert str(e.value) == (
        f"{path}: the algo 'tqc' is sb3-contrib's, which is not installed: pip install \"piezohyd-gym[rl]\""
    )


@pytest.mark.parametrize(
    "lstm_kwargs, message",
    [
        ({"device": "cpu"}, "'device' is not one of bias, dropout; the safe model format refuses others"),
        ({"bidirectional": True}, "'bidirectional' is not one of bias, dropout"),
        ({"dropout": True}, "dropout=True has the wrong type"),
        ("x", "must be a mapping, got 'x'"),
    ],
)
def test_a_recurrent_file_s_lstm_kwargs_are_a_closed_list(tmp_path, lstm_kwargs, message):
    """An LSTM argument could put the network on a real device around the meta build that checks
    its size (a few bytes asking for gigabytes), or give it another output shape: refused by name."""
    model, _ = _tiny("ppo_lstm")
    path = export_policy(model, None, None, tmp_path / "ppo_lstm_s0.safetensors")
    _rewrite_spec(path, **{"policy_kwargs.lstm_kwargs": lstm_kwargs, "policy_kwargs.lstm_hidden_size": 100_000})
    with pytest.raises(
        InputError, match=re.escape(f"{path}: policy_kwargs lstm_kwargs{'' if lstm_kwargs == 'x' else ':'} {message}")
    ):
        load_policy(path)


def test_algo_from_name_takes_the_longest_prefix():
    from piezohyd_gym.agents.rl.models import algo_from_name

    assert [algo_from_name(n) for n in ("ppo_lstm_s0.zip", "ppo_s0.zip", "tqc_residual_s1.zip")] == [
        "ppo_lstm",
        "ppo",
        "tqc",
    ]
    with pytest.raises(InputError, match="expected a prefix ppo_, sac_, td3_, tqc_ or ppo_lstm_"):
        algo_from_name("a2c_s0.zip")


def test_export_refuses_what_the_format_cannot_hold_by_name(tmp_path):
    import torch
    from stable_baselines3 import PPO

    class MyAct(torch.nn.ReLU):
        pass

    env = gym.make("PiezoHydraulic-v0", max_episode_steps=8)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, policy_kwargs=dict(activation_fn=MyAct), device="cpu")
    path = tmp_path / "ppo_s0.safetensors"
    with pytest.raises(InputError, match=r"policy_kwargs activation_fn=.*MyAct is not one of ReLU, Tanh"):
        export_policy(model, None, None, path)
    with pytest.raises(InputError, match="A2C is not one of the algorithms PPO, SAC, TD3, TQC, PPO_LSTM"):
        from stable_baselines3 import A2C

        export_policy(A2C("MlpPolicy", env, device="cpu"), None, None, path)
    assert not path.exists()


# ------------------------------------------------------------------------ bad files, named
def _rewrite_spec(path: pathlib.Path, **changes) -> None:
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    tensors = load_file(str(path))
    spec = json.loads(meta[SPEC_KEY])
    for k, v in changes.items():
        if k.startswith("policy_kwargs."):
            spec["policy_kwargs"][k.split(".", 1)[1]] = v
        else:
            spec[k] = v
    save_file(tensors, str(path), metadata=dict(meta, **{SPEC_KEY: json.dumps(spec)}))


@pytest.fixture
def safe_copy(tmp_path):
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    return policy_path(zpath)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"policy_kwargs.activation_fn": "Evil"}, "policy_kwargs activation_fn='Evil' is not one of ReLU, Tanh"),
        (
            {"policy_kwargs.optimizer_class": "os.system"},
            "policy_kwargs optimizer_class='os.system' is not one of Adam",
        ),
        ({"policy_kwargs.evil": 1}, "policy_kwargs 'evil' is not an argument of ActorCriticPolicy"),
        ({"policy": "EvilPolicy"}, "policy 'EvilPolicy' is not one of PPO's MlpPolicy, CnnPolicy, MultiInputPolicy"),
        ({"algo": "a2c"}, "algo 'a2c' is not one of ppo, sac, td3, tqc, ppo_lstm"),
        ({"version": 99}, "format 'piezohyd-policy' version 99; expected 'piezohyd-policy' version 1"),
        (
            {"policy_kwargs.net_arch": [3]},
            "the weights do not fit PPO MlpPolicy: tensor 'policy.mlp_extractor.policy_net.0.weight' is float32 of "
            "shape (64, 17), the policy_kwargs build float32 of shape (3, 17)",
        ),
        (  # a build of 2**40 units would be 75 TB: built on the meta device, it is compared, not allocated
            {"policy_kwargs.net_arch": [2**40]},
            "the weights do not fit PPO MlpPolicy: tensor 'policy.mlp_extractor.policy_net.0.weight' is float32 of "
            f"shape (64, 17), the policy_kwargs build float32 of shape ({2**40}, 17)",
        ),
        (
            {"policy_kwargs.net_arch": {"pi": [64], "vf": [64, 64]}},
            "the weights do not fit PPO MlpPolicy: unexpected tensor 'policy.mlp_extractor.policy_net.2.bias'",
        ),
        (
            {"policy_kwargs.net_arch": {"pi": [64, 64, 64], "vf": [64, 64]}},
            "the weights do not fit PPO MlpPolicy: no tensor 'policy.mlp_extractor.policy_net.4.weight'",
        ),
        ({"normalization": {"clip_obs": "x", "epsilon": 1e-8}}, "normalization clip_obs must be a finite number"),
        ({"observation_space": {"type": "Dict", "dtype": "float32"}}, "observation_space {'type': 'Dict'"),
        ({"env_wrapper": 5}, "env_wrapper: expected a dotted class name, a mapping"),
        ({"policy_kwargs": [1]}, "the spec's 'policy_kwargs' has the wrong type (list): [1]"),
    ],
)
def test_a_spec_outside_the_closed_lists_is_refused_by_name(safe_copy, changes, message):
    _rewrite_spec(safe_copy, **changes)
    with pytest.raises(InputError, match=re.escape(f"{safe_copy}: {message}")):
        load_sb3_controller(safe_copy)


def test_a_wrapper_name_outside_the_table_is_untrusted(safe_copy):
    _rewrite_spec(safe_copy, env_wrapper="os.path.Wrapper")
    safe_copy.with_suffix(".json").unlink()
    with pytest.raises(UntrustedModelError, match=re.escape(f"{safe_copy}: env_wrapper: 'os.path.Wrapper' is not one")):
        load_sb3_controller(safe_copy)


@pytest.mark.parametrize("how", ["truncated", "garbage", "empty"])
def test_a_bad_safetensors_file_is_named(safe_copy, how):
    data = safe_copy.read_bytes()
    safe_copy.write_bytes({"truncated": data[: len(data) // 2], "garbage": b"\x00\xff" * 100, "empty": b""}[how])
    with pytest.raises(InputError, match=re.escape(f"{safe_copy}: not a readable safetensors model file")):
        load_sb3_controller(safe_copy.with_suffix(".zip"))


BAD_JSON = [
    ("{not json", "not a JSON file"),
    ("[1, 2]", "must be a JSON object (the model's metadata), got list"),
    ('{"env_wrapper": 5}', "env_wrapper: expected a dotted class name"),
    ('{"action_mode": "volts"}', "action_mode must be one of"),
]


@pytest.mark.parametrize(
    "text, message, safe",
    [(t, m, True) for t, m in BAD_JSON]
    + [(t, m, False) for t, m in BAD_JSON]
    + [('{"env_wrapper": null}', "env_wrapper None disagrees with the 'piezohyd_gym.wrappers.AbsoluteVoltage'", True)],
)
def test_a_bad_json_is_named(tmp_path, text, message, safe):
    """Next to the safe file, and next to a zip loaded with trust."""
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=safe)
    jpath = zpath.with_suffix(".json")
    jpath.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the trust warning of the zip
        with pytest.raises(InputError, match=re.escape(f"{jpath}: ") + ".*" + re.escape(message)):
            load_sb3_controller(zpath, trust=not safe)


@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_a_bad_zip_and_a_bad_pickle_are_named_when_trusted(tmp_path, how):
    zpath = _copy_model("ppo_s0", tmp_path / "m")
    data = zpath.read_bytes()
    zpath.write_bytes(data[: len(data) // 2] if how == "truncated" else b"PK\x03\x04" + b"\x00" * 64)
    with (
        pytest.warns(UserWarning),
        pytest.raises(InputError, match=re.escape(f"{zpath}: not a readable SB3 model zip")),
    ):
        load_sb3_controller(zpath, trust=True)
    zpath = _copy_model("ppo_s0", tmp_path / "n")
    vpath = zpath.with_name("ppo_s0_vecnormalize.pkl")
    data = vpath.read_bytes()
    vpath.write_bytes(data[: len(data) // 2] if how == "truncated" else b"garbage")
    with (
        pytest.warns(UserWarning),
        pytest.raises(InputError, match=re.escape(f"{vpath}: not a readable VecNormalize pickle")),
    ):
        load_sb3_controller(zpath, trust=True)


def test_a_model_with_another_observation_shape_is_refused_naming_both(tmp_path):
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    with pytest.raises(
        InputError,
        match=re.escape(
            f"{policy_path(zpath)}: the model expects observations of shape (17,), the benchmark env gives (13,) through its env_wrapper"
        ),
    ):
        sb3_controllers(zpath.parent, {"n_preview": 4})


def _content(path):
    with safe_open(str(path), framework="np") as f:
        return f.metadata(), {k: f.get_tensor(k).tobytes() for k in sorted(f.keys())}


CONVERT_REFUSAL = (
    "converting unpickles the SB3 zip (and its _vecnormalize.pkl), which can run any code in them; "
    "pass --trust-models (trust=True) if you trust its source"
)


def test_convert_writes_a_safe_file_that_loads_without_trust(tmp_path, capsys):
    from piezohyd_gym.cli.main import main

    zpath = _copy_model("td3_s1", tmp_path / "m")
    assert main(["convert", "--trust-models", str(zpath.parent)]) == 0
    out = capsys.readouterr()
    assert f"{zpath} -> {policy_path(zpath)}" in out.out and f"warning: {zpath}: {UNPICKLING}" in out.err
    assert _content(policy_path(zpath)) == _content(shipped_models_dir() / "td3_s1.safetensors")
    assert load_sb3_controller(zpath).path == policy_path(zpath)
    with pytest.warns(UserWarning):
        assert convert_model(zpath, trust=True) == policy_path(zpath)  # again, from the zip
    assert main(["convert", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err == f"piezohyd convert: error: {tmp_path / 'nope'}: no such model file or folder\n"
    with pytest.raises(InputError, match="no such model file or folder"):  # main reports it: --debug shows it
        main(["--debug", "convert", str(tmp_path / "nope")])


def test_convert_unpickles_nothing_without_trust(tmp_path, capsys):
    from piezohyd_gym.cli.main import main

    marker = tmp_path / "ran"
    zpath = _copy_model("ppo_s0", tmp_path / "m")
    _poison_zip(zpath, marker)
    assert main(["convert", str(zpath.parent)]) == 2
    assert capsys.readouterr().err == f"piezohyd convert: error: {zpath}: {CONVERT_REFUSAL}\n"
    with pytest.raises(UntrustedModelError, match=re.escape(f"{zpath}: {CONVERT_REFUSAL}")):
        convert_model(zpath)
    assert not marker.exists() and not policy_path(zpath).exists()
    # the refusal of a zip without its safe file names the command that converts it
    with pytest.raises(UntrustedModelError, match=re.escape(f"(piezohyd convert --trust-models {zpath})")):
        load_sb3_controller(zpath)


def test_the_hpo_metric_loads_the_files_its_own_run_wrote(tmp_path, evil_module):
    """The run's safe file, whatever env_wrapper its config named (a custom one too); without
    a safe file (a model the format cannot hold) the run's own zip, without the trust warning."""
    from piezohyd_gym.agents.hpo.metric import evaluate_model, settle_steps

    name, marker = evil_module
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=True)
    zpath.with_suffix(".json").unlink()
    _rewrite_spec(policy_path(zpath), env_wrapper=[ENV_WRAPPERS[0], name])
    kw = {"max_episode_steps": 300}
    assert np.isfinite(evaluate_model(zpath, 1, 1_000_000, kw, settle_steps(kw)))
    assert marker.exists()  # the run's own custom wrapper
    policy_path(zpath).unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isfinite(evaluate_model(zpath, 1, 1_000_000, kw, settle_steps(kw)))


# ------------------------------------------------------------------- env wrapper arguments
AV, NOISE, DELAY = (f"piezohyd_gym.wrappers.{n}" for n in ("AbsoluteVoltage", "ObservationNoise", "DelayObservation"))


@pytest.mark.parametrize(
    "wrapper, message",
    [
        ([{AV: {"bogus": 1}}], f"env_wrapper: {AV!r} takes no argument 'bogus' (it takes none)"),
        ([AV, {NOISE: {"sigma": 0.1}}], f"env_wrapper: {NOISE!r} takes no argument 'sigma' (its arguments: std)"),
        ([AV, DELAY], f"env_wrapper: {DELAY!r} needs the argument 'delay' (its arguments: delay)"),
        (
            [AV, {NOISE: {"std": 1e300}}],
            f"env_wrapper {[AV, {NOISE: {'std': 1e300}}]!r}: ObservationNoise: std['displacement'] = 1e+300 is too large",
        ),
    ],
)
@pytest.mark.parametrize("where", ["safe file", "json of a trusted zip"])
def test_a_bad_wrapper_argument_is_named_with_its_file(tmp_path, wrapper, message, where):
    """Through the benchmark's folder loading: the arguments a wrapper does not take are
    refused when the file is read, the values it refuses when the benchmark builds it."""
    zpath = _copy_model("ppo_s0", tmp_path / "m", safe=where == "safe file")
    jpath = zpath.with_suffix(".json")
    jpath.write_text(json.dumps(dict(json.loads(jpath.read_text()), env_wrapper=wrapper)))
    named = jpath
    if where == "safe file":
        _rewrite_spec(policy_path(zpath), env_wrapper=wrapper)
        named = policy_path(zpath)
    if "too large" in message and where != "safe file":
        named = zpath  # the trusted zip's controller is named by its zip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the trust warning of the zip
        with pytest.raises(InputError, match=re.escape(f"{named}: {message}")):
            sb3_controllers(zpath.parent, {}, trust=where != "safe file")


def test_a_trusted_custom_wrapper_with_a_bad_argument_is_named(safe_copy, evil_module):
    name, _ = evil_module
    safe_copy.with_suffix(".json").unlink()
    _rewrite_spec(safe_copy, env_wrapper=[ENV_WRAPPERS[0], {name: {"x": 1}}])
    with pytest.raises(InputError, match=re.escape(f"{safe_copy}: env_wrapper: {name!r} takes no argument 'x'")):
        load_sb3_controller(safe_copy, trust=True)


def test_a_config_wrapper_argument_is_checked_when_the_config_is_read():
    from piezohyd_gym.agents.rl.zoo_config import config_from_mapping

    with pytest.raises(ValueError, match=re.escape(f"config: env_wrapper: {AV!r} takes no argument 'bogus'")):
        config_from_mapping({"n_timesteps": 8, "env_wrapper": {AV: {"bogus": 1}}}, "ppo")


# ------------------------------------------------------------------------ deeply nested JSON
def test_a_deeply_nested_spec_or_json_is_named(safe_copy):
    deep = "[" * 200_000 + "]" * 200_000
    jpath = safe_copy.with_suffix(".json")
    jpath.write_text(deep)
    with pytest.raises(InputError, match=re.escape(f"{jpath}: not a JSON file")):
        load_sb3_controller(safe_copy)
    jpath.unlink()
    save_file(load_file(str(safe_copy)), str(safe_copy), metadata={SPEC_KEY: deep})
    with pytest.raises(InputError, match=re.escape(f"{safe_copy}: the {SPEC_KEY!r} spec is nested too deeply")):
        load_sb3_controller(safe_copy)


# ----------------------------------------------------------------- a save cut short by a kill
@pytest.mark.parametrize("step", ["zip", "pickle", "json", "safe file"])
def test_a_save_cut_short_leaves_no_stale_safe_file(tmp_path, monkeypatch, tiny, step):
    """The earlier model's safe file is never left next to the new zip: a save killed at any
    step leaves no safe file (refused, named) or the new model's."""
    import types

    from piezohyd_gym.agents.rl import policy_file, train

    algo, model, _ = tiny
    out = tmp_path / f"{algo}_s0.zip"
    earlier = shipped_models_dir() / f"{algo}_s0.safetensors"  # sb3-contrib's have no shipped v0 model: PPO's
    old = shutil.copy(earlier if earlier.exists() else shipped_models_dir() / "ppo_s0.safetensors", policy_path(out))
    old_content = _content(old)

    class Killed(BaseException):
        pass

    def kill(*args, **kwargs):
        raise Killed

    target = {"zip": (type(model), "save"), "pickle": (train.pickle, "dump"), "json": (train, "atomic_write_text")}
    target["safe file"] = (policy_file, "export_policy")
    monkeypatch.setattr(*target[step], kill)
    a = types.SimpleNamespace(model_out=out, curve_out=tmp_path / "curve.csv")
    with pytest.raises(Killed):
        train._save_model_outputs(model, a, {"env_wrapper": None}, [])
    assert not policy_path(out).exists() or _content(policy_path(out)) != old_content
    monkeypatch.undo()
    train._save_model_outputs(model, a, {"env_wrapper": None}, [])
    assert load_sb3_controller(out).path == policy_path(out) and _content(policy_path(out)) != old_content


# --------------------------------------------------------------- the CLI's --trust-models
def test_the_benchmark_cli_loads_a_zip_only_with_trust_models_and_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    """A folder with only a zip: refused without --trust-models (one line, exit 2); with it
    loaded, the trust warning printed as one ``warning:`` line (the run itself is stubbed)."""
    from piezohyd_gym.cli import benchmark as cli_benchmark
    from piezohyd_gym.cli.main import main

    zpath = _copy_model("ppo_s0", tmp_path / "m")
    argv = [
        "benchmark",
        "--track",
        "legacy_v0",
        "--models",
        str(zpath.parent),
        "--no-classical",
        "--quick",
        "--results",
        str(tmp_path / "r"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"piezohyd benchmark: error: {zpath}: an SB3 zip") and err.count("\n") == 1

    class Ran(Exception):
        pass

    loaded = {}

    def stub(ctrls, **kwargs):
        loaded.update(ctrls)
        raise Ran

    monkeypatch.setattr(cli_benchmark, "run_benchmark", stub)
    with pytest.raises(Ran):
        main([*argv, "--trust-models"])
    assert list(loaded) == ["ppo_s0"] and loaded["ppo_s0"].path == zpath
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln]
    assert lines == [
        f"warning: {zpath}: {UNPICKLING} and ppo_s0_vecnormalize.pkl, which runs any code in them "
        "(trusted: --trust-models / trust=True); piezohyd convert --trust-models writes its safe ppo_s0.safetensors"
    ]
