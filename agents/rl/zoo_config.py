"""Hyperparameter files of rl-baselines3-zoo (``configs/<algo>.yml``), read as the zoo reads them.

::

    PiezoHydraulic-v0:
      n_timesteps: !!float 1e6      # total environment steps
      policy: 'MlpPolicy'
      n_envs: 16                    # sub-envs (here: of the native vector env)
      normalize: true               # VecNormalize (or "dict(norm_obs=True, norm_reward=False)")
      env_kwargs: {}                # keyword arguments of PiezoHydraulic-v0
      env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage   # optional: Gymnasium wrapper(s)
      learning_rate: !!float 3e-4   # or 'lin_3e-4' (linear decay to 0)
      policy_kwargs: "dict(net_arch=[64, 64])"
      ...                           # any other keyword argument of the SB3 algorithm

Only the zoo's own keys: the same file trains with ``piezohyd train`` and with
``python -m rl_zoo3.train --env PiezoHydraulic-v0 --gym-packages piezohyd_gym --conf-file
configs/<algo>.yml``.  The file has exactly one top-level key, the env id.  Besides the
keys above (and ``noise_type`` / ``noise_std`` for the action noise of TD3/SAC), every key
must be a keyword argument of the algorithm's constructor; an unknown key raises
``ValueError`` naming it, and so do the zoo keys that the native training cannot honour
(:data:`ZOO_ONLY_KEYS`: use ``rl_zoo3.train`` for those).

As in the zoo: ``env_wrapper`` is a dotted class name, a one-entry mapping ``{name:
kwargs}``, or a list of those, applied in order; ``normalize`` gets the algorithm's
``gamma`` when the file sets one.  ``piezohyd train`` keeps the native batched env, so
each wrapper must have a vector form, its ``vector_wrapper`` attribute (e.g.
:class:`piezohyd_gym.wrappers.AbsoluteVoltageVector`).  ``policy_kwargs`` (and a
``normalize`` string) are parsed by a small safe evaluator of ``dict(...)`` expressions --
literals, lists, tuples, nested ``dict(...)`` and the activation classes ``nn.ReLU``,
``nn.Tanh``, ... -- never by ``eval`` (the zoo evals them: keep to that subset).
"""

from __future__ import annotations

import ast
import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._yaml_files import read_yaml
from piezohyd_gym.envs import ENV_ID

__all__ = [
    "ALGOS",
    "CONTRIB_ALGOS",
    "LEGACY_ALGOS",
    "algo_class",
    "META_KEYS",
    "ZOO_ONLY_KEYS",
    "AlgoConfig",
    "parse_dict_expr",
    "load_algo_config",
    "config_from_mapping",
    "linear_schedule",
    "env_wrapper_spec",
    "ENV_WRAPPERS",
    "ACTIVATIONS",
    "check_env_wrapper_names",
    "check_wrapper_kwargs",
    "vector_env_wrapper",
]

#: the algorithms of ``piezohyd train`` / ``tune``, by rl-baselines3-zoo's names: SB3's PPO, SAC
#: and TD3, and sb3-contrib's TQC and RecurrentPPO (``ppo_lstm``)
ALGOS = ("ppo", "sac", "td3", "tqc", "ppo_lstm")
#: the algorithms of sb3-contrib (in the ``[rl]`` extra)
CONTRIB_ALGOS = ("tqc", "ppo_lstm")
#: the algorithms the legacy benchmark (``piezohyd benchmark --track legacy_v0 --retrain``) trains,
#: each with its shipped ``configs/<algo>.yml``
LEGACY_ALGOS = ("ppo", "sac", "td3")
META_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "env_wrapper", "noise_type", "noise_std")
#: rl-baselines3-zoo keys that ``piezohyd train`` refuses: its evaluation and the benchmark
#: feed the models single, unwrapped observations of the native vector env
ZOO_ONLY_KEYS = ("frame_stack", "vec_env_wrapper", "callback", "monitor_kwargs")
#: constructor arguments set by the training command, not by the file
_RESERVED = ("self", "policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model")
_SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
#: the activation classes (of ``torch.nn``) a config's ``policy_kwargs`` and a model file may name
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Identity")
_NN_NAMES = ACTIVATIONS
#: the env wrappers a model file may name (its ``env_wrapper``), by the exact dotted names the
#: configs write; each is looked up in :mod:`piezohyd_gym.wrappers`, no module is imported by name
ENV_WRAPPERS = tuple(
    f"piezohyd_gym.wrappers.{n}"
    for n in ("AbsoluteVoltage", "ObservationNoise", "DelayObservation", "TrackingErrorFilter", "ObservationHistory")
) + ("piezohyd_gym.agents.rl.residual.ResidualOnClassical",)


class _DictExprError(ValueError):
    pass


def algo_class(algo: str):
    """The class of ``algo`` (one of :data:`ALGOS`): SB3's ``PPO``, ``SAC``, ``TD3``, or
    sb3-contrib's ``TQC`` and ``RecurrentPPO`` (``"ppo_lstm"``); without sb3-contrib installed
    the latter two raise ``ImportError`` naming the package."""
    key = algo.lower()
    if key not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {ALGOS}")
    if key in CONTRIB_ALGOS:
        try:
            import sb3_contrib
        except ImportError:
            raise ImportError(
                f'the algo {key!r} is sb3-contrib\'s, which is not installed: pip install "piezohyd-gym[rl]"'
            ) from None
        return {"tqc": sb3_contrib.TQC, "ppo_lstm": sb3_contrib.RecurrentPPO}[key]
    import stable_baselines3 as sb3

    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[key]


def _eval_node(node: ast.AST, where: str) -> Any:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        v = _eval_node(node.operand, where)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _DictExprError(f"{where}: unary sign on a non-number")
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.List):
        return [_eval_node(e, where) for e in node.elts]
    if isinstance(node, ast.Tuple):
        return tuple(_eval_node(e, where) for e in node.elts)
    if isinstance(node, ast.Dict):
        if any(k is None for k in node.keys):
            raise _DictExprError(f"{where}: '**' is not allowed")
        return {_eval_node(k, where): _eval_node(v, where) for k, v in zip(node.keys, node.values)}
    if isinstance(node, ast.Call):
        if not (isinstance(node.func, ast.Name) and node.func.id == "dict") or node.args:
            raise _DictExprError(f"{where}: only dict(key=value, ...) calls are allowed, got {ast.unparse(node)!r}")
        out = {}
        for kw in node.keywords:
            if kw.arg is None:
                raise _DictExprError(f"{where}: '**' is not allowed")
            out[kw.arg] = _eval_node(kw.value, where)
        return out
    if isinstance(node, (ast.Attribute, ast.Name)):
        text = ast.unparse(node)
        name = text.rsplit(".", 1)[-1]
        prefix = text[: -len(name)].rstrip(".")
        if name in _NN_NAMES and prefix in ("nn", "th.nn", "torch.nn", ""):
            import torch.nn as nn

            return getattr(nn, name)
        if text in ("True", "False", "None"):
            return {"True": True, "False": False, "None": None}[text]
        raise _DictExprError(f"{where}: name {text!r} is not allowed (only nn.{'/'.join(_NN_NAMES)})")
    raise _DictExprError(f"{where}: {type(node).__name__} is not allowed in {ast.unparse(node)!r}")


def parse_dict_expr(text: str | dict, where: str = "policy_kwargs") -> dict:
    """Parse a zoo-style ``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"`` safely.

    Also accepts a ``{...}`` literal or an already parsed mapping.
    """
    if isinstance(text, dict):
        return dict(text)
    if not isinstance(text, str):
        raise ValueError(f"{where} must be a string like 'dict(net_arch=[64, 64])' or a mapping, got {text!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{where}: cannot parse {text!r}: {exc.msg}") from None
    try:
        value = _eval_node(tree.body, where)
    except _DictExprError as exc:
        raise ValueError(str(exc)) from None
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a dict, got {text!r}")
    return value


def linear_schedule(initial: float) -> Callable[[float], float]:
    """Linear decay from ``initial`` to 0 over training (``progress_remaining`` 1 -> 0)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def _schedule(key: str, value: Any) -> Any:
    if isinstance(value, str):
        if value.startswith("lin_"):
            try:
                return linear_schedule(float(value[4:]))
            except ValueError:
                pass
        raise ValueError(f"{key}: expected a number or 'lin_<number>', got {value!r}")
    return value


# --------------------------------------------------------------------- env_wrapper
def env_wrapper_spec(value: Any, where: str = "env_wrapper") -> Any:
    """A zoo-style ``env_wrapper`` value in its stored (JSON) form, checked for shape.

    ``None``, a dotted class name, a one-entry mapping ``{name: kwargs}`` or a list of
    those (classes are written as their dotted names); an empty list is ``None``.
    """
    if value is None:
        return None
    items = value if isinstance(value, list) else [value]
    out: list[Any] = []
    for item in items:
        if isinstance(item, type):
            out.append(f"{item.__module__}.{item.__qualname__}")
        elif isinstance(item, str) and item.strip():
            out.append(item.strip())
        elif isinstance(item, dict) and len(item) == 1 and isinstance(next(iter(item)), str):
            name, kwargs = next(iter(item.items()))
            if kwargs is None:
                kwargs = {}
            if not isinstance(kwargs, dict):
                raise ValueError(f"{where}: the keyword arguments of {name!r} must be a mapping, got {kwargs!r}")
            out.append({name: dict(kwargs)})
        else:
            raise ValueError(
                f"{where}: expected a dotted class name, a mapping {{name: kwargs}} or a list of those, got {item!r}"
            )
    if not out:
        return None
    return out if isinstance(value, list) else out[0]


def _wrapper_entries(spec: Any) -> list[tuple[str, dict]]:
    items = [] if spec is None else (spec if isinstance(spec, list) else [spec])
    return [(next(iter(i)), next(iter(i.values()))) if isinstance(i, dict) else (i, {}) for i in items]


def check_env_wrapper_names(spec: Any, where: str = "env_wrapper", trust: bool = False) -> Any:
    """``spec`` (see :func:`env_wrapper_spec`) checked for shape and, unless ``trust``, for names:
    each wrapper must be one of :data:`ENV_WRAPPERS`.  The keyword arguments of a wrapper of the
    table are bound to its vector form's constructor (:func:`check_wrapper_kwargs`: an unknown or
    missing one raises ``ValueError`` naming it); a trusted name outside it is checked so when
    :func:`vector_env_wrapper` imports it.

    A model file naming another class would have its module imported (run) when the model is
    loaded; that name raises :class:`~piezohyd_gym.errors.UntrustedModelError` naming it, and
    nothing is imported.  Returns the stored form of ``spec``.
    """
    from piezohyd_gym.errors import UntrustedModelError

    spec = env_wrapper_spec(spec, where)
    for name, kwargs in _wrapper_entries(spec):
        if name in ENV_WRAPPERS:
            vec = getattr(_wrapper_class(name, where), "vector_wrapper", None)
            if vec is not None:
                check_wrapper_kwargs(name, vec, kwargs, where)
        elif not trust:
            raise UntrustedModelError(
                f"{where}: {name!r} is not one of the package's env wrappers ({', '.join(ENV_WRAPPERS)}); "
                f"loading it would import (run) the module {name.rpartition('.')[0] or name!r}: "
                "pass --trust-models (trust=True) only if you trust the model's source"
            )
    return spec


def check_wrapper_kwargs(name: str, vector_wrapper: Any, kwargs: dict, where: str = "env_wrapper") -> None:
    """``kwargs`` bound to the constructor of ``vector_wrapper`` (the vector form of the wrapper
    ``name``, after its env argument): an argument it does not take or a required one missing
    raises ``ValueError`` naming it and the accepted ones.  The values are the wrapper's to check."""
    try:
        sig = inspect.signature(vector_wrapper)
    except (TypeError, ValueError):  # no signature to read (a builtin): its constructor checks
        return
    params = list(sig.parameters.values())[1:]  # after the env
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    accepted = [p.name for p in params if p.kind in named]
    shown = f"its arguments: {', '.join(accepted)}" if accepted else "it takes none"
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        unknown = [k for k in kwargs if k not in accepted]
        if unknown:
            raise ValueError(f"{where}: {name!r} takes no argument {unknown[0]!r} ({shown})")
    missing = [p.name for p in params if p.kind in named and p.default is p.empty and p.name not in kwargs]
    if missing:
        raise ValueError(f"{where}: {name!r} needs the argument {missing[0]!r} ({shown})")
    try:
        sig.bind(None, **kwargs)
    except TypeError as exc:
        raise ValueError(f"{where}: {name!r}: {exc}") from None


def _wrapper_class(name: str, where: str) -> type:
    """The class of a wrapper name: one of :data:`ENV_WRAPPERS` from the package, else imported."""
    if name in ENV_WRAPPERS:  # the project's own modules: imported by their known name
        module, _, attr = name.rpartition(".")
        return getattr(importlib.import_module(module), attr)
    return _import_class(name, where)


def _import_class(name: str, where: str) -> type:
    module, _, attr = name.rpartition(".")
    if not module:
        raise ValueError(f"{where}: {name!r} is not a dotted class name (module.Class)")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"{where}: cannot import {module!r} for {name!r}: {exc}") from None
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise ValueError(f"{where}: module {module!r} has no {attr!r}") from None


def vector_env_wrapper(spec: Any, where: str = "env_wrapper") -> Callable[[Any], Any] | None:
    """The native-vector-env form of a zoo ``env_wrapper`` value: ``wrap(vector_env)``, or ``None``.

    Each wrapper class must name its vector form in a ``vector_wrapper`` attribute (a
    Gymnasium ``VectorWrapper`` taking the same keyword arguments); one without raises
    ``ValueError`` naming it, and so does a keyword argument that its constructor does not take
    or a required one missing (:func:`check_wrapper_kwargs`; the values are checked when the
    wrapper is built).  Wrappers apply in the order given, as in the zoo.  A name of
    :data:`ENV_WRAPPERS` is taken from the package; any other dotted name is imported, as the
    zoo does for its configs -- a model file's names are checked first
    (:func:`check_env_wrapper_names`, by :func:`~piezohyd_gym.agents.rl.models.load_sb3_controller`).
    """
    spec = env_wrapper_spec(spec, where)
    chain = []
    for name, kwargs in _wrapper_entries(spec):
        cls = _wrapper_class(name, where)
        vec = getattr(cls, "vector_wrapper", None)
        if vec is None:
            raise ValueError(
                f"{where}: {name!r} has no vector form (a 'vector_wrapper' attribute) for the native vector env "
                "of piezohyd train; train this config with python -m rl_zoo3.train"
            )
        check_wrapper_kwargs(name, vec, kwargs, where)
        chain.append((vec, kwargs))
    if not chain:
        return None

    def wrap(venv):
        for vec, kwargs in chain:
            venv = vec(venv, **kwargs)
        return venv

    return wrap


# -------------------------------------------------------------------------- config
@dataclass
class AlgoConfig:
    """The parsed hyperparameter file of one algorithm."""

    algo: str
    path: Path | None
    n_timesteps: int
    policy: str
    n_envs: int
    normalize: dict | None  # VecNormalize kwargs, None = off
    env_kwargs: dict = field(default_factory=dict)
    hyperparams: dict = field(default_factory=dict)  # constructor kwargs, parsed
    raw: dict = field(default_factory=dict)  # the file's mapping as read
    env_wrapper: Any = None  # the zoo env_wrapper value (stored form, see env_wrapper_spec), None = none
    wrap_vector_env: Callable[[Any], Any] | None = None  # its native-vector-env form (vector_env_wrapper)


def _algo_kwargs(algo: str) -> set[str]:

    sig = inspect.signature(algo_class(algo).__init__)
    return {p for p in sig.parameters if p not in _RESERVED}


def load_algo_config(path: str | Path, algo: str, what: str = "config") -> AlgoConfig:
    """Read and validate ``path`` for ``algo``; unknown keys raise ``ValueError`` naming them, a file
    that cannot be read or is not YAML ``InputError`` naming ``what`` and the file
    (:func:`~piezohyd_gym._yaml_files.read_yaml`)."""
    path = Path(path)
    doc = read_yaml(path, what)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping with the top-level key {ENV_ID!r}")
    extra = [k for k in doc if k != ENV_ID]
    if extra:
        raise ValueError(f"{path}: unknown top-level key {extra[0]!r}; the only allowed key is {ENV_ID!r}")
    if ENV_ID not in doc or not isinstance(doc[ENV_ID], dict):
        raise ValueError(f"{path}: missing the mapping {ENV_ID!r}:")
    raw = dict(doc[ENV_ID])
    return config_from_mapping(raw, algo, path)


def config_from_mapping(raw: dict, algo: str, path: Path | None = None) -> AlgoConfig:
    """Validate a zoo-style mapping (the part under the env id)."""
    where = str(path) if path else "config"
    allowed = _algo_kwargs(algo)
    if "action_mode" in raw:
        raise ValueError(
            f"{where}: 'action_mode' is not an rl-baselines3-zoo key; for absolute voltage commands write "
            "env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage (for increments, no env_wrapper)"
        )
    for k in raw:
        if k in ZOO_ONLY_KEYS:
            raise ValueError(
                f"{where}: {k!r} is an rl-baselines3-zoo key that piezohyd train does not support (its evaluation "
                "and the benchmark feed the models the native env's observations); train this config with "
                "python -m rl_zoo3.train"
            )
        if k not in META_KEYS and k not in allowed:
            raise ValueError(
                f"{where}: unknown key {k!r} for {algo.upper()}; allowed are {', '.join(META_KEYS)} and the "
                f"{algo.upper()} arguments {', '.join(sorted(allowed))}"
            )
    hp: dict[str, Any] = {}
    for k, v in raw.items():
        if k in META_KEYS:
            continue
        if k == "policy_kwargs":
            v = parse_dict_expr(v, f"{where}: policy_kwargs")
        elif k in _SCHEDULE_KEYS:
            v = _schedule(k, v)
        elif k == "train_freq" and isinstance(v, list):
            v = tuple(v)
        hp[k] = v
    if "n_timesteps" not in raw:
        raise ValueError(f"{where}: missing n_timesteps")
    n_timesteps = raw["n_timesteps"]
    if isinstance(n_timesteps, str):
        n_timesteps = float(n_timesteps)
    n_timesteps = int(n_timesteps)
    n_envs = int(raw.get("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"{where}: n_envs must be >= 1, got {n_envs}")
    norm = raw.get("normalize", False)
    if isinstance(norm, str):
        norm = parse_dict_expr(norm, f"{where}: normalize")
    elif norm is True:
        norm = {}
    elif norm is False or norm is None:
        norm = None
    elif not isinstance(norm, dict):
        raise ValueError(f"{where}: normalize must be a bool or 'dict(...)', got {norm!r}")
    if norm is not None and "gamma" in raw:
        norm = dict(norm, gamma=raw["gamma"])  # as rl-baselines3-zoo: VecNormalize discounts with the algo's gamma
    env_kwargs = raw.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"{where}: env_kwargs must be a mapping, got {env_kwargs!r}")
    noise_type = raw.get("noise_type")
    if noise_type is not None:
        from stable_baselines3.common.noise import (
            NormalActionNoise,
            OrnsteinUhlenbeckActionNoise,
        )

        std = float(raw.get("noise_std", 0.1))
        cls = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}.get(noise_type)
        if cls is None:
            raise ValueError(f"{where}: noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")
        hp["action_noise"] = cls(mean=np.zeros(1), sigma=std * np.ones(1))
    elif "noise_std" in raw:
        raise ValueError(f"{where}: noise_std needs noise_type")
    wrapper = env_wrapper_spec(raw.get("env_wrapper"), f"{where}: env_wrapper")
    return AlgoConfig(
        algo=algo,
        env_wrapper=wrapper,
        wrap_vector_env=vector_env_wrapper(wrapper, f"{where}: env_wrapper"),
        path=path,
        n_timesteps=n_timesteps,
        policy=str(raw.get("policy", "MlpPolicy")),
        n_envs=n_envs,
        normalize=norm,
        env_kwargs=dict(env_kwargs),
        hyperparams=hp,
        raw=raw,
    )
