"""The project's own model file: a policy that loads without unpickling (``<model>.safetensors``).

An SB3 zip holds pickled Python objects and a ``_vecnormalize.pkl`` is a pickle: loading
either runs whatever code the file names.  ``<stem>.safetensors`` (written next to
``<stem>.zip`` by ``piezohyd train`` and ``piezohyd convert``) is a
`safetensors <https://huggingface.co/docs/safetensors>`_ file, a container of plain tensors
and string metadata with no path to code execution.  It holds

* the tensors: the policy's ``state_dict`` (``policy.<name>``), the VecNormalize observation
  statistics (``obs_rms.mean``, ``obs_rms.var``, ``obs_rms.count``, float64 as SB3 keeps
  them) and the bounds of the observation and action spaces (``observation_space.low`` /
  ``.high``, ``action_space.low`` / ``.high``, in the spaces' dtype);
* in its metadata header, under ``piezohyd_policy``, a JSON spec: ``format`` and
  ``version`` (:data:`FORMAT`, :data:`VERSION`), ``algo`` (one of
  :data:`~piezohyd_gym.agents.rl.zoo_config.ALGOS`), ``policy`` (a name of the algorithm's
  ``policy_aliases``, e.g. ``MlpPolicy``), ``policy_kwargs`` (the policy's constructor
  arguments: plain numbers, booleans, strings, lists and mappings of them, and the classes
  ``activation_fn`` / ``features_extractor_class`` / ``optimizer_class`` by a name of
  :data:`~piezohyd_gym.agents.rl.zoo_config.ACTIVATIONS`, :data:`FEATURES_EXTRACTORS`,
  :data:`OPTIMIZERS`), ``normalization`` (``clip_obs`` and ``epsilon`` of VecNormalize, or
  ``null``), the spaces' kinds and dtypes, and ``env_wrapper`` (names of
  :data:`~piezohyd_gym.agents.rl.zoo_config.ENV_WRAPPERS`).

:func:`load_policy` reads the file, rebuilds the policy class of the project's SB3 from those
names (never a module path from the file; first on torch's ``meta`` device, to compare its
tensors' names, shapes and dtypes with the file's), loads the weights with ``strict=True`` and puts
the policy in evaluation mode; :class:`ObservationNormalizer` applies the statistics exactly
as ``VecNormalize.normalize_obs`` does.  An SB3 model's ``predict`` is its policy's
``predict``, so the loaded policy acts bit for bit as the zip does (``tests/test_model_safety.py``).
:func:`export_policy` writes the file and refuses, by name, anything the format cannot hold.
"""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_open
from piezohyd_gym.agents.rl.zoo_config import ACTIVATIONS, ALGOS, algo_class, check_env_wrapper_names, env_wrapper_spec
from piezohyd_gym.errors import InputError, UntrustedModelError

__all__ = [
    "FORMAT",
    "VERSION",
    "SUFFIX",
    "FEATURES_EXTRACTORS",
    "OPTIMIZERS",
    "ObservationNormalizer",
    "LoadedPolicy",
    "model_stem",
    "policy_path",
    "export_policy",
    "load_policy",
]

FORMAT = "piezohyd-policy"
VERSION = 1
SUFFIX = ".safetensors"
#: the metadata key of the JSON spec
SPEC_KEY = "piezohyd_policy"
#: the feature extractors (of ``stable_baselines3.common.torch_layers``) a model file may name
FEATURES_EXTRACTORS = ("FlattenExtractor",)
#: the optimizers (of ``torch.optim``) a model file may name (only built, never stepped, when loaded)
OPTIMIZERS = ("Adam", "AdamW", "RMSprop", "SGD")
#: the ``lstm_kwargs`` (of ``torch.nn.LSTM``) a recurrent model file may give, with their types: the
#: others would place the LSTM on a device (around the ``meta`` build that checks the sizes) or
#: change its output's shape from what the policy's layers take
LSTM_KWARGS = {"bias": bool, "dropout": (int, float)}
#: the space dtypes a model file may name
_DTYPES = ("float32", "float64")
#: constructor arguments that are not kwargs of the file: the spaces (tensors) and the schedule (a dummy)
_NOT_KWARGS = ("self", "observation_space", "action_space", "lr_schedule")


def _class_tables() -> dict[str, dict[str, type]]:
    import torch
    from stable_baselines3.common import torch_layers

    return {
        "activation_fn": {n: getattr(torch.nn, n) for n in ACTIVATIONS},
        "features_extractor_class": {n: getattr(torch_layers, n) for n in FEATURES_EXTRACTORS},
        "optimizer_class": {n: getattr(torch.optim, n) for n in OPTIMIZERS},
    }


def model_stem(model_path: str | Path) -> str:
    """The model's name without its suffix (``ppo_s0.zip`` and ``ppo_s0.safetensors`` -> ``ppo_s0``),
    from which the names of its other files are made."""
    name = Path(model_path).name
    for suffix in (".zip", SUFFIX):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def policy_path(model_path: str | Path) -> Path:
    """``<model stem>.safetensors`` next to the model (``ppo_s0.zip`` -> ``ppo_s0.safetensors``)."""
    p = Path(model_path)
    return p.with_name(model_stem(p) + SUFFIX)


class ObservationNormalizer:
    """VecNormalize's observation normalization from its statistics, without VecNormalize.

    ``normalize_obs`` computes ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``
    in float64 and returns float32, as ``VecNormalize.normalize_obs`` (``norm_obs=True``)
    does; it never updates the statistics.  ``obs_rms`` holds ``mean``, ``var`` and ``count``
    as SB3's ``RunningMeanStd`` does.
    """

    norm_obs = True
    training = False
    norm_reward = False

    def __init__(self, mean: np.ndarray, var: np.ndarray, count: float, clip_obs: float, epsilon: float):
        from stable_baselines3.common.running_mean_std import RunningMeanStd

        self.obs_rms = RunningMeanStd(shape=np.shape(mean))
        self.obs_rms.mean = np.asarray(mean, np.float64)
        self.obs_rms.var = np.asarray(var, np.float64)
        self.obs_rms.count = float(count)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        rms = self.obs_rms
        return np.clip((obs - rms.mean) / np.sqrt(rms.var + self.epsilon), -self.clip_obs, self.clip_obs).astype(
            np.float32
        )

    def __repr__(self) -> str:
        return f"ObservationNormalizer(shape={self.obs_rms.mean.shape}, clip_obs={self.clip_obs:g})"


@dataclass
class LoadedPolicy:
    """What :func:`load_policy` returns: the SB3 policy (evaluation mode), the normalizer
    (``None``: the model saw raw observations), the ``env_wrapper`` value and the spec."""

    policy: Any
    normalizer: ObservationNormalizer | None
    env_wrapper: Any
    algo: str
    spec: dict


# ------------------------------------------------------------------------------ export
def _plain(value: Any, where: str) -> Any:
    """``value`` as plain JSON data (tuples become lists), or ``InputError`` naming ``where``."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{where}: {value!r} is not finite; the safe model format stores finite numbers only")
        return value
    if isinstance(value, (np.integer, np.floating)):
        return _plain(value.item(), where)
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise InputError(f"{where}: key {k!r} is not a string; the safe model format stores string keys only")
            out[k] = _plain(v, f"{where}[{k!r}]")
        return out
    raise InputError(
        f"{where}: {value!r} ({type(value).__name__}) cannot be stored in the safe model format "
        "(numbers, booleans, strings, lists and mappings of those only)"
    )


def _box_spec(space: Any, name: str, tensors: dict, where: str) -> dict:
    from gymnasium import spaces

    if type(space) is not spaces.Box:
        raise InputError(f"{where}: the {name} {space} is not a gymnasium Box; the safe model format stores Box only")
    dtype = np.dtype(space.dtype).name
    if dtype not in _DTYPES:
        raise InputError(f"{where}: the {name} has dtype {dtype}; the safe model format stores {', '.join(_DTYPES)}")
    tensors[f"{name}.low"] = np.ascontiguousarray(space.low)
    tensors[f"{name}.high"] = np.ascontiguousarray(space.high)
    return {"type": "Box", "dtype": dtype}


def _algo_of(model: Any, where: str) -> str:
    for algo in ALGOS:
        try:
            cls = algo_class(algo)
        except ImportError:  # sb3-contrib absent: none of its models can be at hand
            continue
        if type(model) is cls:
            return algo
    raise InputError(
        f"{where}: {type(model).__name__} is not one of the algorithms {', '.join(a.upper() for a in ALGOS)}"
    )


def _constructor_parameters(policy: Any) -> dict[str, Any]:
    """The policy's constructor arguments: SB3's ``_get_constructor_parameters``, and for
    sb3-contrib's recurrent policies the LSTM arguments it leaves out (sb3-contrib 2.9 keeps
    them only in the zip's ``policy_kwargs``), read back from the built LSTM."""
    params = dict(policy._get_constructor_parameters())
    lstm = getattr(policy, "lstm_actor", None)
    if lstm is not None and hasattr(policy, "lstm_hidden_state_shape"):
        params.update(
            lstm_hidden_size=lstm.hidden_size,
            n_lstm_layers=lstm.num_layers,
            shared_lstm=policy.shared_lstm,
            enable_critic_lstm=policy.enable_critic_lstm,
            lstm_kwargs=dict(policy.lstm_kwargs),
        )
    return params


def export_policy(model: Any, vecnormalize: Any, env_wrapper: Any, path: str | Path) -> Path:
    """Write ``model`` (an SB3 PPO / SAC / TD3 or an sb3-contrib TQC / RecurrentPPO), its observation statistics (a ``VecNormalize``
    or an :class:`ObservationNormalizer`; ``None``: none) and its ``env_wrapper`` value to
    ``path`` (a ``.safetensors`` file, written atomically); returns ``path``.

    Refuses (:class:`~piezohyd_gym.errors.InputError`, naming it) a policy class that is not
    one of the algorithm's ``policy_aliases``, a constructor argument the format cannot hold
    (a class outside the closed tables, an object), a space that is not a float ``Box``, and
    dict-observation statistics.  ``env_wrapper`` is stored as given (its shape checked);
    :func:`load_policy` refuses names outside :data:`~piezohyd_gym.agents.rl.zoo_config.ENV_WRAPPERS`.
    """
    import torch
    from safetensors.torch import save

    path = Path(path)
    where = str(path)
    algo = _algo_of(model, where)
    policy = model.policy
    aliases = algo_class(algo).policy_aliases
    policy_name = next((n for n, cls in aliases.items() if type(policy) is cls), None)
    if policy_name is None:
        raise InputError(
            f"{where}: the policy class {type(policy).__name__} is not one of {algo.upper()}'s "
            f"{', '.join(aliases)}; the safe model format rebuilds only those"
        )
    tables = _class_tables()
    kwargs: dict[str, Any] = {}
    for key, value in _constructor_parameters(policy).items():
        if key in _NOT_KWARGS:
            continue
        if key in tables:
            name = next((n for n, cls in tables[key].items() if value is cls), None)
            if name is None:
                shown = f"{value.__module__}.{value.__qualname__}" if isinstance(value, type) else repr(value)
                raise InputError(
                    f"{where}: policy_kwargs {key}={shown} is not one of {', '.join(tables[key])}; "
                    "the safe model format names only those"
                )
            kwargs[key] = name
        else:
            kwargs[key] = _plain(value, f"{where}: policy_kwargs {key}")
            if key == "lstm_kwargs":
                _lstm_kwargs(kwargs[key], f"{where}: policy_kwargs lstm_kwargs")
    tensors: dict[str, Any] = {}
    spec: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "algo": algo,
        "policy": policy_name,
        "policy_kwargs": kwargs,
        "observation_space": _box_spec(policy.observation_space, "observation_space", tensors, where),
        "action_space": _box_spec(policy.action_space, "action_space", tensors, where),
        "normalization": None,
        "env_wrapper": env_wrapper_spec(env_wrapper, f"{where}: env_wrapper"),
    }
    if vecnormalize is not None and getattr(vecnormalize, "norm_obs", True):
        rms = vecnormalize.obs_rms
        if isinstance(rms, dict):
            raise InputError(f"{where}: dict-observation statistics cannot be stored in the safe model format")
        tensors["obs_rms.mean"] = np.asarray(rms.mean, np.float64)
        tensors["obs_rms.var"] = np.asarray(rms.var, np.float64)
        tensors["obs_rms.count"] = np.asarray([rms.count], np.float64)
        spec["normalization"] = {
            "clip_obs": _plain(float(vecnormalize.clip_obs), f"{where}: clip_obs"),
            "epsilon": _plain(float(vecnormalize.epsilon), f"{where}: epsilon"),
        }
    out = {k: torch.from_numpy(np.array(v, copy=True)) for k, v in tensors.items()}
    for k, v in policy.state_dict().items():
        out[f"policy.{k}"] = v.detach().cpu().clone().contiguous()
    # one metadata entry: safetensors writes them in a hash map's order; one keeps the bytes reproducible
    data = save(out, metadata={SPEC_KEY: json.dumps(spec, allow_nan=False)})
    with atomic_open(path, "wb") as f:
        f.write(data)
    return path


# -------------------------------------------------------------------------------- load
def _read(path: Path) -> tuple[dict, dict]:
    """The spec and the tensors of ``path``; a file that is not such a safetensors file raises ``InputError``."""
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no __iter__
    except FileNotFoundError:
        raise InputError(f"{path}: no such model file") from None
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for a bad file
        raise InputError(f"{path}: not a readable safetensors model file ({type(exc).__name__}: {exc})") from None
    if SPEC_KEY not in meta:
        raise InputError(f"{path}: a safetensors file without the {SPEC_KEY!r} spec of a piezohyd model")
    try:
        spec = json.loads(meta[SPEC_KEY])
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: the {SPEC_KEY!r} spec is not JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: the {SPEC_KEY!r} spec is nested too deeply to read") from None
    if not isinstance(spec, dict):
        raise InputError(f"{path}: the {SPEC_KEY!r} spec must be a JSON object, got {type(spec).__name__}")
    if spec.get("format") != FORMAT or spec.get("version") != VERSION:
        raise InputError(
            f"{path}: format {spec.get('format')!r} version {spec.get('version')!r}; expected {FORMAT!r} version {VERSION}"
        )
    return spec, tensors


def _field(spec: dict, key: str, types: type | tuple, path: Path) -> Any:
    if key not in spec:
        raise InputError(f"{path}: the spec has no {key!r}")
    value = spec[key]
    if not isinstance(value, types):
        raise InputError(f"{path}: the spec's {key!r} has the wrong type ({type(value).__name__}): {value!r}")
    return value


def _tensor(tensors: dict, key: str, path: Path, dtype: str, shape: tuple | None = None) -> np.ndarray:
    if key not in tensors:
        raise InputError(f"{path}: no tensor {key!r}")
    a = tensors[key].numpy()
    if a.dtype.name != dtype or (shape is not None and a.shape != shape):
        raise InputError(
            f"{path}: tensor {key!r} is {a.dtype.name} of shape {a.shape}; expected {dtype}"
            + ("" if shape is None else f" of shape {shape}")
        )
    return a


def _box(spec: dict, name: str, tensors: dict, path: Path):
    from gymnasium import spaces

    s = _field(spec, name, dict, path)
    if s.get("type") != "Box" or s.get("dtype") not in _DTYPES:
        raise InputError(f"{path}: {name} {s!r}: expected a Box of dtype {' or '.join(_DTYPES)}")
    low = _tensor(tensors, f"{name}.low", path, s["dtype"])
    high = _tensor(tensors, f"{name}.high", path, s["dtype"], low.shape)
    return spaces.Box(low=low, high=high, dtype=np.dtype(s["dtype"]))


def _policy_kwargs(spec: dict, policy_class: type, path: Path) -> dict:
    raw = _field(spec, "policy_kwargs", dict, path)
    allowed = [p for p in inspect.signature(policy_class.__init__).parameters if p not in _NOT_KWARGS]
    tables = _class_tables()
    kwargs = {}
    for key, value in raw.items():
        if key not in allowed:
            raise InputError(
                f"{path}: policy_kwargs {key!r} is not an argument of {policy_class.__name__} ({', '.join(allowed)})"
            )
        if key in tables:
            if not isinstance(value, str) or value not in tables[key]:
                raise InputError(f"{path}: policy_kwargs {key}={value!r} is not one of {', '.join(tables[key])}")
            kwargs[key] = tables[key][value]
        elif key == "lstm_kwargs":
            kwargs[key] = _lstm_kwargs(value, f"{path}: policy_kwargs lstm_kwargs")
        else:
            kwargs[key] = value  # plain JSON data: numbers, strings, lists, mappings
    return kwargs


def _lstm_kwargs(value: Any, where: str) -> dict | None:
    """``value`` if it holds only :data:`LSTM_KWARGS` of their types, else ``InputError`` naming the key."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a mapping, got {value!r}")
    for k, v in value.items():
        if k not in LSTM_KWARGS:
            raise InputError(
                f"{where}: {k!r} is not one of {', '.join(LSTM_KWARGS)}; the safe model format refuses others"
            )
        if isinstance(v, bool) is not (LSTM_KWARGS[k] is bool) or not isinstance(v, LSTM_KWARGS[k]):
            raise InputError(f"{where}: {k}={v!r} has the wrong type")
    return value


def _meta_state(policy_class: type, obs_space: Any, act_space: Any, kwargs: dict, path: Path, built: str) -> dict:
    """The ``state_dict`` of the policy the file's names and ``policy_kwargs`` build, built on
    torch's ``meta`` device: shapes and dtypes, no memory, whatever sizes the file asks for."""
    import torch

    # SB3 moves its sub-networks to the policy's device (the CPU for a policy without parameters yet)
    meta = type(policy_class.__name__, (policy_class,), {"device": property(lambda self: torch.device("meta"))})
    try:
        with torch.device("meta"):
            policy = meta(obs_space, act_space, policy_class._dummy_schedule, **kwargs)
    except (TypeError, ValueError, KeyError, AssertionError, RuntimeError) as exc:
        raise InputError(f"{path}: cannot build {built} from its policy_kwargs ({exc})") from None
    return policy.state_dict()


def _dtype(tensor: Any) -> str:
    return str(tensor.dtype).removeprefix("torch.")


def _check_weights(expected: dict, state: dict, path: Path, built: str) -> None:
    """The file's ``policy.*`` tensors against the rebuilt policy's: the first missing, extra or
    differently shaped or typed one raises ``InputError`` naming it."""
    for key, want in expected.items():
        got = state.get(key)
        if got is None:
            raise InputError(f"{path}: the weights do not fit {built}: no tensor 'policy.{key}'")
        if tuple(got.shape) != tuple(want.shape) or got.dtype != want.dtype:
            raise InputError(
                f"{path}: the weights do not fit {built}: tensor 'policy.{key}' is {_dtype(got)} of shape "
                f"{tuple(got.shape)}, the policy_kwargs build {_dtype(want)} of shape {tuple(want.shape)}"
            )
    extra = sorted(k for k in state if k not in expected)
    if extra:
        raise InputError(f"{path}: the weights do not fit {built}: unexpected tensor 'policy.{extra[0]}'")


def load_policy(path: str | Path, device: str = "cpu", trust: bool = False) -> LoadedPolicy:
    """Load a model file written by :func:`export_policy`; nothing in it is unpickled or imported.

    A file that is not one (truncated, garbage, another format or version, a missing or
    ill-typed entry, weights that do not fit the rebuilt network, an env wrapper argument its
    constructor does not take) raises :class:`~piezohyd_gym.errors.InputError` naming it.  The
    network is first built on torch's ``meta`` device, which allocates nothing, and its tensor
    names, shapes and dtypes are compared with the file's; only a file that fits is built for
    real, so ``policy_kwargs`` cannot make it allocate more than its own weights.  An
    ``env_wrapper`` outside :data:`~piezohyd_gym.agents.rl.zoo_config.ENV_WRAPPERS` raises
    :class:`~piezohyd_gym.errors.UntrustedModelError` unless ``trust`` (then the wrapper's
    module is imported when the controller is built, as for a zoo config).
    """
    import torch

    path = Path(path)
    spec, tensors = _read(path)
    algo = _field(spec, "algo", str, path)
    if algo not in ALGOS:
        raise InputError(f"{path}: algo {algo!r} is not one of {', '.join(ALGOS)}")
    try:
        aliases = algo_class(algo).policy_aliases
    except ImportError as exc:  # an sb3-contrib model without sb3-contrib
        raise InputError(f"{path}: {exc}") from None
    policy_name = _field(spec, "policy", str, path)
    if policy_name not in aliases:
        raise InputError(f"{path}: policy {policy_name!r} is not one of {algo.upper()}'s {', '.join(aliases)}")
    policy_class = aliases[policy_name]
    kwargs = _policy_kwargs(spec, policy_class, path)
    obs_space = _box(spec, "observation_space", tensors, path)
    act_space = _box(spec, "action_space", tensors, path)
    try:
        env_wrapper = check_env_wrapper_names(spec.get("env_wrapper"), f"{path}: env_wrapper", trust)
    except UntrustedModelError:
        raise
    except ValueError as exc:  # the value's shape or a wrapper's argument, named by zoo_config
        raise InputError(str(exc)) from None
    normalizer = None
    norm = spec.get("normalization")
    if norm is not None:
        if not isinstance(norm, dict):
            raise InputError(f"{path}: normalization must be an object with clip_obs and epsilon, got {norm!r}")
        nums = {}
        for key in ("clip_obs", "epsilon"):
            v = norm.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"{path}: normalization {key} must be a finite number >= 0, got {v!r}")
            nums[key] = v
        shape = obs_space.shape
        normalizer = ObservationNormalizer(
            _tensor(tensors, "obs_rms.mean", path, "float64", shape),
            _tensor(tensors, "obs_rms.var", path, "float64", shape),
            float(_tensor(tensors, "obs_rms.count", path, "float64", (1,))[0]),
            **nums,
        )
    state = {k[len("policy.") :]: v for k, v in tensors.items() if k.startswith("policy.")}
    built = f"{algo.upper()} {policy_name}"
    _check_weights(_meta_state(policy_class, obs_space, act_space, kwargs, path, built), state, path, built)
    try:
        policy = policy_class(obs_space, act_space, policy_class._dummy_schedule, **kwargs)
    except (TypeError, ValueError, KeyError, AssertionError) as exc:
        raise InputError(f"{path}: cannot build {built} from its policy_kwargs ({exc})") from None
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise InputError(f"{path}: the weights do not fit {algo.upper()} {policy_name}: {exc}") from None
    policy = policy.to(torch.device(device))
    policy.set_training_mode(False)
    return LoadedPolicy(policy=policy, normalizer=normalizer, env_wrapper=env_wrapper, algo=algo, spec=spec)
