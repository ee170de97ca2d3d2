"""Trained Stable-Baselines3 agents as controllers (with their VecNormalize statistics).

``results/models/<algo>_s<seed>.safetensors`` is the project's own model file
(:mod:`piezohyd_gym.agents.rl.policy_file`): the policy's weights, its observation
statistics and its env wrapper by name, loaded without unpickling anything.
:func:`load_sb3_controller` loads it whenever it lies next to the model, and opens nothing
else.  ``<algo>_s<seed>.zip`` (the SB3 model file, which training and resume use) and
``<algo>_s<seed>_vecnormalize.pkl`` (the VecNormalize statistics of a model trained with
``normalize``) are pickles, whose loading can run any code: without a safe file next to
them they are refused (:class:`~piezohyd_gym.errors.UntrustedModelError`) unless
``trust=True`` (``--trust-models``), and then loaded with a warning; see ``docs/safety.md``.
:class:`NormalizedPolicy` applies the statistics before ``predict``, so the model sees the
observations it was trained on.

A model trained on a wrapped env (``env_wrapper`` in its config, e.g. the absolute-voltage
commands of :class:`piezohyd_gym.wrappers.AbsoluteVoltage`) acts on that wrapped env: its
metadata (``<model>.json``) names the wrapper, and :class:`NormalizedPolicy` carries it
as :meth:`~NormalizedPolicy.wrap_vector_env`, which :func:`~piezohyd_gym.agents.evaluation.rollout.rollout`
(so the evaluation and the benchmark) applies to the native vector env.
"""

from __future__ import annotations

import json
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym.agents.rl.action_modes import env_wrapper_from_metadata
from piezohyd_gym.agents.rl.policy_file import SUFFIX, load_policy, model_stem, policy_path
from piezohyd_gym.agents.rl.zoo_config import (
    ALGOS,
    algo_class,
    check_env_wrapper_names,
    env_wrapper_spec,
    vector_env_wrapper,
)
from piezohyd_gym.errors import InputError, UntrustedModelError

__all__ = [
    "algo_from_name",
    "vecnormalize_path",
    "model_files",
    "NormalizedPolicy",
    "TrustedModelWarning",
    "load_sb3_controller",
    "load_model_metadata",
    "convert_model",
]


def algo_from_name(path: str | Path) -> str:
    """The algorithm of a model file from its name prefix (``ppo_``, ``sac_``, ``td3_``, ``tqc_``,
    ``ppo_lstm_``: :data:`ALGOS`)."""
    name = Path(path).name.lower()
    # the longest name first: ppo_lstm_s0 is RecurrentPPO's, not PPO's
    m = re.match(rf"^({'|'.join(sorted(ALGOS, key=len, reverse=True))})(_|\.|$)", name)
    if not m:
        prefixes = ", ".join(f"{a}_" for a in ALGOS[:-1]) + f" or {ALGOS[-1]}_"
        raise InputError(f"cannot tell the algorithm of {Path(path).name!r}: expected a prefix {prefixes}")
    return m.group(1)


def vecnormalize_path(model_path: str | Path) -> Path:
    """``<model stem>_vecnormalize.pkl`` next to the model."""
    p = Path(model_path)
    return p.with_name(f"{model_stem(p)}_vecnormalize.pkl")


def model_files(models_dir: str | Path) -> list[Path]:
    """The models of a folder, one path per model stem, sorted by name: ``<stem>.safetensors``
    where there is one (what :func:`load_sb3_controller` loads), else ``<stem>.zip``."""
    found: dict[str, Path] = {}
    for p in sorted(Path(models_dir).iterdir()):
        if p.is_file() and p.name.endswith((".zip", SUFFIX)) and not p.name.startswith("."):
            stem = model_stem(p)
            if stem not in found or p.name.endswith(SUFFIX):
                found[stem] = p
    return [found[k] for k in sorted(found)]


class NormalizedPolicy:
    """An SB3 model behind its VecNormalize observation normalization and its env wrapper.

    ``model`` is an SB3 algorithm or its policy (a safe model file holds the policy; both
    ``predict`` alike, the algorithm through its policy).  ``vecnormalize`` is a
    ``VecNormalize`` (live, during training, or loaded from its pickle) or an
    :class:`~piezohyd_gym.agents.rl.policy_file.ObservationNormalizer` (from a safe file);
    only its ``normalize_obs`` is used, which does not update the statistics.
    ``env_wrapper`` is the zoo-style ``env_wrapper`` value the model was trained with
    (``None``: the bare env; ``where`` names it in an error).  ``predict`` returns the model's actions, which are actions
    of the *wrapped* env: step ``wrap_vector_env(env)``, not ``env`` (the rollout does).
    """

    def __init__(self, model: Any, vecnormalize: Any = None, env_wrapper: Any = None, where: str = "env_wrapper"):
        self.model = model
        self.vecnormalize = vecnormalize
        self.env_wrapper = env_wrapper_spec(env_wrapper, where)
        self._wrap = vector_env_wrapper(self.env_wrapper, where)
        self.metadata: dict[str, Any] = {}  # the model's .json (load_sb3_controller fills it)
        self.path: Path | None = None  # the file it was loaded from
        self.algo: str | None = None

    def wrap_vector_env(self, env: Any) -> Any:
        """The native vector env as this model acts on it (wrapped by its ``env_wrapper``)."""
        return env if self._wrap is None else self._wrap(env)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raw = np.asarray(observation, np.float32)
        obs = raw if self.vecnormalize is None else self.vecnormalize.normalize_obs(raw)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)

    def __repr__(self) -> str:
        norm = ", normalized" if self.vecnormalize is not None else ""
        wrap = f", {self.env_wrapper}" if self.env_wrapper is not None else ""
        name = self.algo.upper() if self.algo else type(self.model).__name__
        return f"NormalizedPolicy({name}{norm}{wrap})"


class TrustedModelWarning(UserWarning):
    """A pickled model file being loaded because its source is trusted (``--trust-models`` /
    ``trust=True``): the message names the file."""


def _controller(model: Any, vecnormalize: Any, env_wrapper: Any, where: str) -> NormalizedPolicy:
    """:class:`NormalizedPolicy`, a wrapper that cannot be built for its arguments an ``InputError`` naming ``where``."""
    try:
        return NormalizedPolicy(model, vecnormalize, env_wrapper=env_wrapper, where=where)
    except InputError:
        raise
    except ValueError as exc:  # a trusted wrapper's import or arguments, named by zoo_config
        raise InputError(str(exc)) from None


def load_vecnormalize(path: str | Path):
    """A ``VecNormalize`` from its pickle, without an env (only for ``normalize_obs``).

    Unpickling runs code the file names: only for a file from a source you trust.
    """
    try:
        with open(path, "rb") as f:
            vn = pickle.load(f)
    except Exception as exc:  # noqa: BLE001 - whatever a bad pickle raises, the file is named
        raise InputError(f"{path}: not a readable VecNormalize pickle ({type(exc).__name__}: {exc})") from None
    if not hasattr(vn, "normalize_obs"):
        raise InputError(f"{path}: holds a {type(vn).__name__}, not VecNormalize statistics")
    vn.training = False
    vn.norm_reward = False
    return vn


def load_model_metadata(meta_path: str | Path) -> dict:
    """The model's ``<stem>.json`` as a mapping (``{}`` when there is none); a file that is not
    a JSON object raises :class:`~piezohyd_gym.errors.InputError` naming it."""
    meta_path = Path(meta_path)
    if not meta_path.exists():
        return {}
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{meta_path}: not a JSON file ({exc})") from None
    except RecursionError:
        raise InputError(f"{meta_path}: not a JSON file this reader can read (nested too deeply)") from None
    if not isinstance(meta, dict):
        raise InputError(f"{meta_path}: must be a JSON object (the model's metadata), got {type(meta).__name__}")
    return meta


def _metadata_wrapper(meta: dict, meta_path: Path, trust: bool) -> Any:
    """The ``env_wrapper`` the metadata names (or an old ``action_mode`` means), its names checked."""
    where = f"{meta_path}: env_wrapper"
    try:
        return check_env_wrapper_names(env_wrapper_from_metadata(meta, str(meta_path)), where, trust)
    except UntrustedModelError:
        raise
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _refuse_untrusted(path: Path) -> None:
    safe = policy_path(path)
    raise UntrustedModelError(
        f"{path}: an SB3 zip (and its _vecnormalize.pkl) is a pickle, and loading it can run any code in it; "
        f"there is no {safe.name} (the safe format) next to it. If you trust its source, convert it "
        f"(piezohyd convert --trust-models {path}) or load it with --trust-models (trust=True)"
    )


def _load_sb3_zip(path: Path, algo: str, device: str):
    """The SB3 model of ``path`` (unpickled: trusted callers only); a bad file raises ``InputError``."""
    if not path.is_file():
        raise InputError(f"{path}: no such model file")
    try:
        return algo_class(algo).load(path, device=device)
    except (
        zipfile.BadZipFile,
        EOFError,
        KeyError,
        AssertionError,
        RuntimeError,
        pickle.UnpicklingError,
        ValueError,
        OSError,
    ) as exc:
        raise InputError(f"{path}: not a readable SB3 model zip ({type(exc).__name__}: {exc})") from None


def load_sb3_controller(
    path: str | Path, algo: str | None = None, device: str = "cpu", trust: bool = False
) -> NormalizedPolicy:
    """The controller of the model ``path`` (``<stem>.zip`` or ``<stem>.safetensors``).

    Where ``<stem>.safetensors`` exists it is loaded (:func:`~piezohyd_gym.agents.rl.policy_file.load_policy`)
    and the zip and ``_vecnormalize.pkl`` are not opened.  Otherwise the SB3 zip and its
    VecNormalize pickle, which can execute code, are refused with
    :class:`~piezohyd_gym.errors.UntrustedModelError` naming the file, unless ``trust`` --
    then they are loaded after a :class:`TrustedModelWarning` naming the file.  The env wrapper comes from
    the safe file, else from the metadata ``<stem>.json`` (``env_wrapper``, or an old
    ``action_mode``); a wrapper name outside
    :data:`~piezohyd_gym.agents.rl.zoo_config.ENV_WRAPPERS` is refused without importing it
    (unless ``trust``), and so is a ``.json`` whose wrapper disagrees with the safe file's.
    A truncated or garbage model file, normalization file or ``.json`` raises
    :class:`~piezohyd_gym.errors.InputError` naming it.  ``algo``: the algorithm (default
    from the name prefix, :func:`algo_from_name`; a safe file's own must agree).
    """
    path = Path(path)
    safe = path if path.name.endswith(SUFFIX) else policy_path(path)
    meta_path = path.with_name(model_stem(path) + ".json")
    meta = load_model_metadata(meta_path)
    if safe == path or safe.exists():
        loaded = load_policy(safe, device=device, trust=trust)
        if algo is not None and algo.lower() != loaded.algo:
            raise InputError(f"{safe}: a {loaded.algo.upper()} model, not {algo.upper()}")
        if "env_wrapper" in meta or "action_mode" in meta:
            named = _metadata_wrapper(meta, meta_path, trust)
            if named != loaded.env_wrapper:
                raise InputError(
                    f"{meta_path}: env_wrapper {named!r} disagrees with the {loaded.env_wrapper!r} of {safe.name}"
                )
        ctrl = _controller(loaded.policy, loaded.normalizer, loaded.env_wrapper, f"{safe}: env_wrapper")
        ctrl.algo, ctrl.metadata, ctrl.path = loaded.algo, meta, safe
        return ctrl
    if not trust:
        _refuse_untrusted(path)
    return _load_trusted_zip(path, algo, device, meta, meta_path)


def _load_trusted_zip(path: Path, algo: str | None, device: str, meta: dict, meta_path: Path) -> NormalizedPolicy:
    """The controller of the SB3 zip ``path`` and its pickle, unpickled after a warning naming them."""
    vpath = vecnormalize_path(path)
    warnings.warn(
        f"{path}: unpickling an SB3 zip{' and ' + vpath.name if vpath.exists() else ''}, which runs any code "
        f"in them (trusted: --trust-models / trust=True); piezohyd convert --trust-models writes its safe "
        f"{policy_path(path).name}",
        TrustedModelWarning,
        stacklevel=3,
    )
    algo = (algo or algo_from_name(path)).lower()
    wrapper = _metadata_wrapper(meta, meta_path, trust=True)
    model = _load_sb3_zip(path, algo, device)
    vn = load_vecnormalize(vpath) if vpath.exists() else None
    ctrl = _controller(model, vn, wrapper, f"{meta_path}: env_wrapper")
    ctrl.algo, ctrl.metadata, ctrl.path = algo, meta, path
    return ctrl


def convert_model(path: str | Path, check_observations: int = 256, trust: bool = False) -> Path:
    """Write ``<stem>.safetensors`` next to the SB3 model ``path`` (``<stem>.zip`` with its
    ``_vecnormalize.pkl`` and ``.json``) and return it; the zip and pickle stay.

    Loading the zip unpickles it: convert only models from a source you trust, and say so
    with ``trust=True`` (``--trust-models``; the zip is loaded with its warning); without it
    the zip is refused (:class:`~piezohyd_gym.errors.UntrustedModelError` naming it).  The safe file is written from the zip (replacing one that exists),
    then loaded back, and its actions must equal the zip's bit for bit on ``check_observations``
    observations drawn from the observation space (``InputError`` otherwise, the file removed).
    """
    from piezohyd_gym.agents.rl.policy_file import export_policy

    path = Path(path)
    if path.name.endswith(SUFFIX) or not path.name.endswith(".zip"):
        raise InputError(f"{path}: expected an SB3 model zip <algo>_s<seed>.zip to convert")
    if not trust:
        raise UntrustedModelError(
            f"{path}: converting unpickles the SB3 zip (and its _vecnormalize.pkl), which can run any code in "
            "them; pass --trust-models (trust=True) if you trust its source"
        )
    safe = policy_path(path)
    meta_path = path.with_name(model_stem(path) + ".json")
    src = _load_trusted_zip(path, None, "cpu", load_model_metadata(meta_path), meta_path)
    export_policy(src.model, src.vecnormalize, src.env_wrapper, safe)
    back = load_sb3_controller(safe)
    space = src.model.observation_space
    space.seed(0)
    obs = np.stack([space.sample() for _ in range(check_observations)])
    if not np.array_equal(src.predict(obs)[0], back.predict(obs)[0]):
        safe.unlink()
        raise InputError(f"{path}: the converted policy acts differently from the zip; {safe.name} removed")
    return safe
