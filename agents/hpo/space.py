"""The search space of ``piezohyd tune``: a ``configs/<algo>_search.yml`` file, read and checked.

The file (see :func:`load_search_space`) names a base config (rl-baselines3-zoo style,
:mod:`piezohyd_gym.agents.rl.zoo_config`), the per-trial budget ``n_timesteps``, ``fixed``
values, the ``search`` distributions (zoo style: ``float`` / ``int`` with ``low``, ``high``,
``log``, ``step``; ``categorical`` with ``choices``) and, optionally, ``enqueue``: trials to
run first (e.g. the shipped config, as the study's baseline; :func:`enqueue_trials`).  Each
trial's values are drawn by :func:`suggest` and written, over the base, as a complete
config by :func:`config_yaml`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezohyd_gym._yaml_files import read_yaml
from piezohyd_gym.agents.rl.zoo_config import config_from_mapping
from piezohyd_gym.envs import ENV_ID
from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import shipped_config

__all__ = ["SearchSpace", "load_search_space", "enqueue_trials", "suggest", "config_yaml"]

#: search-space keys that make no sense to search (the budget is the file's n_timesteps)
_NOT_SEARCHABLE = ("n_timesteps",)
_DIST_KEYS = {
    "float": {"low", "high", "log", "step"},
    "int": {"low", "high", "log", "step"},
    "categorical": {"choices"},
}


@dataclass
class SearchSpace:
    """A parsed ``configs/<algo>_search.yml``."""

    algo: str
    path: Path | None
    base: Path  # the base config file
    base_raw: dict  # its mapping (under the env id), as read
    n_timesteps: int  # training budget of one trial
    fixed: dict = field(default_factory=dict)
    search: dict[str, dict] = field(default_factory=dict)  # name -> normalized distribution spec
    #: trials to run first (the file's ``enqueue``): each a mapping of searched keys to values in
    #: the space; keys it leaves out are sampled
    enqueue: list[dict[str, Any]] = field(default_factory=list)

    def mapping(self, params: dict[str, Any], n_timesteps: int | None = None) -> dict:
        """The zoo mapping of a trial: base, then ``fixed``, then ``params``; ``n_timesteps`` if given."""
        m = {**self.base_raw, **self.fixed, **params}
        if n_timesteps is not None:
            m["n_timesteps"] = int(n_timesteps)
        return m

    def identity(self) -> dict:
        """What a study records of its search space (a rerun must match it)."""
        ident = {"base": self.base_raw, "fixed": self.fixed, "search": self.search}
        if self.enqueue:  # absent when empty, so the studies made before ``enqueue`` existed still match
            ident["enqueue"] = self.enqueue
        return ident


def _number(value: Any, where: str) -> float:
    """A YAML number; also ``"1e-5"``, which YAML 1.1 (PyYAML) reads as a string."""
    if isinstance(value, bool):
        raise InputError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected a number, got {value!r}") from None


def _distribution_spec(name: str, d: Any, where: str) -> dict:
    if not isinstance(d, dict) or "type" not in d:
        raise InputError(
            f"{where}: search: {name}: expected a mapping with a 'type' (float, int or categorical), got {d!r}"
        )
    kind = d["type"]
    if kind not in _DIST_KEYS:
        raise InputError(f"{where}: search: {name}: type must be float, int or categorical, got {kind!r}")
    extra = set(d) - _DIST_KEYS[kind] - {"type"}
    if extra:
        raise InputError(f"{where}: search: {name}: unknown key {sorted(extra)[0]!r} for type {kind}")
    if kind == "categorical":
        choices = d.get("choices")
        if not isinstance(choices, list) or not choices:
            raise InputError(f"{where}: search: {name}: categorical needs a non-empty list 'choices'")
        for c in choices:
            if c is not None and not isinstance(c, (str, int, float, bool)):
                raise InputError(
                    f"{where}: search: {name}: choices must be scalars (write nested values as zoo strings), got {c!r}"
                )
        return {"type": kind, "choices": list(choices)}
    for k in ("low", "high"):
        if k not in d:
            raise InputError(f"{where}: search: {name}: {kind} needs '{k}'")
    low, high = _number(d["low"], f"{where}: search: {name}: low"), _number(d["high"], f"{where}: search: {name}: high")
    log = bool(d.get("log", False))
    step = d.get("step")
    if kind == "int":
        if int(low) != low or int(high) != high:
            raise InputError(f"{where}: search: {name}: int bounds must be integers, got {low!r}, {high!r}")
        low, high = int(low), int(high)
        step = 1 if step is None else int(_number(step, f"{where}: search: {name}: step"))
    else:
        low, high = float(low), float(high)
        step = None if step is None else float(_number(step, f"{where}: search: {name}: step"))
    if not low < high:
        raise InputError(f"{where}: search: {name}: need low < high, got {low!r}, {high!r}")
    if log and low <= 0:
        raise InputError(f"{where}: search: {name}: a log scale needs low > 0, got {low!r}")
    if log and step not in (None, 1):
        raise InputError(f"{where}: search: {name}: step and log cannot be combined")
    return {"type": kind, "low": low, "high": high, "log": log, "step": step}


def _candidates(spec: dict) -> list[Any]:
    return list(spec["choices"]) if spec["type"] == "categorical" else [spec["low"], spec["high"]]


def _resolve_base(base: str | Path, search_path: Path | None, where: str) -> Path:
    """The file of the search file's ``base``: beside the search file, then as written, then shipped."""
    p = Path(base)
    if p.is_absolute() and p.is_file():
        return p
    if search_path is not None and (search_path.parent / p).is_file():
        return search_path.parent / p
    if p.is_file():
        return p
    try:
        return shipped_config(str(base))
    except FileNotFoundError:
        raise InputError(
            f"{where}: base {base}: no such file (beside the search file, in the working folder or shipped)"
        ) from None


def load_search_space(path: str | Path, algo: str, base: str | Path | None = None) -> SearchSpace:
    """Read and check a search-space file (format: ``configs/ppo_search.yml``).

    ``base`` (a path) replaces the file's ``base``.  Every key of ``fixed`` and ``search``
    is checked as the zoo config reads it, with each categorical choice and each range's
    ends, so a bad space fails here with the key named, not in trial 17.
    """
    path = Path(path)
    doc = read_yaml(path, "--search")
    where = f"--search {path}"
    if not isinstance(doc, dict):
        raise InputError(f"{where}: expected a mapping with the keys base, n_timesteps, fixed, search")
    unknown = set(doc) - {"base", "n_timesteps", "fixed", "search", "enqueue"}
    if unknown:
        raise InputError(
            f"{where}: unknown key {sorted(unknown)[0]!r}; expected base, n_timesteps, fixed, search, enqueue"
        )
    if base is not None:
        base_path, base_what = Path(base), "--config"
    else:
        base_path, base_what = _resolve_base(doc.get("base", f"{algo}.yml"), path, where), f"{where}: base"
    base_doc = read_yaml(base_path, base_what)
    if not isinstance(base_doc, dict) or not isinstance(base_doc.get(ENV_ID), dict):
        raise InputError(f"{base_what} {base_path}: missing the mapping {ENV_ID!r}:")
    base_raw = dict(base_doc[ENV_ID])
    if "n_timesteps" not in doc:
        raise InputError(f"{where}: missing n_timesteps (the training budget of one trial)")
    n_timesteps = int(_number(doc["n_timesteps"], f"{where}: n_timesteps"))
    fixed = doc.get("fixed") or {}
    search = doc.get("search") or {}
    if not isinstance(fixed, dict) or not isinstance(search, dict):
        raise InputError(f"{where}: fixed and search must be mappings")
    if not search:
        raise InputError(f"{where}: search is empty: nothing to tune")
    for k in _NOT_SEARCHABLE:
        if k in fixed or k in search:
            raise InputError(f"{where}: {k} is the top-level per-trial budget, not a fixed or searched key")
    specs = {name: _distribution_spec(name, d, where) for name, d in search.items()}
    enqueue = _enqueue_list(doc.get("enqueue"), specs, where)
    space = SearchSpace(
        algo=algo,
        path=path,
        base=Path(base_path),
        base_raw=base_raw,
        n_timesteps=n_timesteps,
        fixed=dict(fixed),
        search=specs,
        enqueue=enqueue,
    )
    # every value the search can produce must be a valid config value
    first = {name: _candidates(s)[0] for name, s in specs.items()}
    try:
        config_from_mapping(space.mapping(first), algo, Path(f"{where} (base {base_path})"))
    except InputError:
        raise
    except ValueError as exc:  # the zoo config's refusal of a key or value of the file
        raise InputError(str(exc)) from None
    for name, s in specs.items():
        for value in _candidates(s)[1:]:
            try:
                config_from_mapping(space.mapping({**first, name: value}), algo)
            except ValueError as exc:
                raise InputError(f"{where}: search: {name}: the value {value!r} is refused: {exc}") from None
    for i, params in enumerate(enqueue):
        try:
            config_from_mapping(space.mapping({**first, **params}), algo)
        except ValueError as exc:
            raise InputError(f"{where}: enqueue[{i}] is refused: {exc}") from None
    return space


def _in_space(value: Any, s: dict) -> bool:
    if s["type"] == "categorical":  # True == 1 in Python: a boolean matches only a boolean
        return any(value == c and isinstance(value, bool) == isinstance(c, bool) for c in s["choices"])
    if s["type"] == "int" and int(value) != value:
        return False
    if not s["low"] <= value <= s["high"]:
        return False
    step = s["step"]
    if step is None or (s["type"] == "int" and step == 1):
        return True
    k = (value - s["low"]) / step
    return abs(k - round(k)) <= 1e-9 * max(1.0, abs(k))


def _enqueue_list(raw: Any, specs: dict[str, dict], where: str) -> list[dict[str, Any]]:
    """The search file's ``enqueue``: trials run first (e.g. the shipped config, as the study's baseline)."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise InputError(f"{where}: enqueue must be a list of mappings (searched key -> value), got {raw!r}")
    out = []
    for i, params in enumerate(raw):
        if not isinstance(params, dict) or not params:
            raise InputError(
                f"{where}: enqueue[{i}]: expected a non-empty mapping of searched keys to values, got {params!r}"
            )
        entry = {}
        for name, value in params.items():
            if name not in specs:
                raise InputError(f"{where}: enqueue[{i}]: {name!r} is not a searched key (search: {', '.join(specs)})")
            s = specs[name]
            if s["type"] != "categorical":  # a number, also "1e-4" (a string to YAML 1.1), as for low / high
                value = _number(value, f"{where}: enqueue[{i}]: {name}")
                value = float(value) if s["type"] == "float" else value
            if not _in_space(value, s):
                if s["type"] == "categorical":
                    span = s["choices"]
                else:
                    span = f"[{s['low']}, {s['high']}]" + (
                        f" in steps of {s['step']}" if s["step"] not in (None, 1) else ""
                    )
                raise InputError(f"{where}: enqueue[{i}]: {name}: {value!r} is outside the search space {span}")
            entry[name] = int(value) if s["type"] == "int" else value
        if entry in out:
            raise InputError(f"{where}: enqueue[{i}] repeats an earlier entry")
        out.append(entry)
    return out


def _same_params(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if set(a) != set(b):
        return False
    for k, v in a.items():
        w = b[k]
        if isinstance(v, float) and isinstance(w, (int, float)) and not isinstance(w, bool):
            if not math.isclose(v, w, rel_tol=1e-9, abs_tol=0.0):
                return False
        elif v != w or isinstance(v, bool) != isinstance(w, bool):
            return False
    return True


def enqueue_trials(study: Any, space: SearchSpace) -> int:
    """Queue the search file's ``enqueue`` trials that the study does not hold yet; returns how many.

    Called by :func:`tune` on the study it opens before any worker starts, so a rerun (or the
    same command run later on another machine) queues none of them twice.  An entry is held by a
    trial of any state that was given exactly those values (a FAIL whose retry carries them on
    included), except a trial that ended ``skipped`` (it never trained: a worker found the
    study's target already reached), so such an entry is queued again.
    """
    held = [
        t.system_attrs.get("fixed_params") or t.params
        for t in study.get_trials(deepcopy=False)
        if "skipped" not in t.user_attrs
    ]
    n = 0
    for params in space.enqueue:
        if not any(_same_params(params, h) for h in held):
            study.enqueue_trial(params, user_attrs={"enqueued": True})
            n += 1
    return n


def suggest(trial: Any, space: SearchSpace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, s in space.search.items():
        if s["type"] == "categorical":
            out[name] = trial.suggest_categorical(name, s["choices"])
        elif s["type"] == "int":
            out[name] = trial.suggest_int(name, s["low"], s["high"], step=s["step"], log=s["log"])
        else:
            out[name] = trial.suggest_float(name, s["low"], s["high"], step=s["step"], log=s["log"])
    return out


def config_yaml(mapping: dict, header: str = "") -> str:
    import yaml

    lines = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return lines + yaml.safe_dump({ENV_ID: mapping}, sort_keys=False, default_flow_style=False)
