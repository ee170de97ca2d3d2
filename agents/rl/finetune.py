"""RL fine-tuning from a model file's actor: ``piezohyd train --init-policy FILE``.

The DAgger student of :mod:`piezohyd_gym.agents.rl.dagger` is TD3's actor in the safe model
format; fine-tuning it with TD3 starts a fresh TD3 whose actor (and target actor) are the
file's, on the same observations: the same ``env_wrapper`` and observation statistics.  The
critic starts untrained, and an actor that follows an untrained critic forgets what it was
taught, so for the first ``actor_warmup_steps`` environment steps the actor is held fixed
(:class:`ActorWarmup`) while the critic learns the values of the student's own behaviour;
exploration noise (the config's ``noise_type``) comes on top of the student's action from the
first step (``learning_starts: 0`` in ``configs/td3_finetune.yml``: no uniform random actions).

With ``anchor_alpha`` > 0 (``--anchor-alpha``) the actor is also kept near the file's, as
TD3+BC keeps its actor near the data (Fujimoto & Gu 2021, "A minimalist approach to offline
reinforcement learning"): its loss becomes ``-lambda Q(s, pi(s)) + (pi(s) - pi_0(s))^2`` with
``lambda = alpha / mean |Q|`` over the batch and ``pi_0`` the file's actor, frozen
(:func:`anchor_actor`).  Without it, TD3's actor follows the critic's action gradient alone,
which on the deploy track took the student from 0.18 to 0.61 RMSE within 10 000 steps of
its warm-up's end (docs/design/learned-controllers.md).

The file's observation statistics become the training VecNormalize's and stay fixed (the
actor's inputs mean what they meant when it was fitted); the config must normalize
observations and not rewards (``normalize: "dict(norm_obs=True, norm_reward=False)"``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from piezohyd_gym.errors import InputError

__all__ = [
    "FINETUNE_ALGOS",
    "init_record",
    "init_actor",
    "anchor_actor",
    "ActorWarmup",
    "check_normalize",
    "check_start",
]

#: the algorithms whose actor a model file can start (deterministic actors of one layout)
FINETUNE_ALGOS = ("td3",)


def check_normalize(normalize: dict | None, path: Path, where: str) -> None:
    """The config's ``normalize`` must hold the file's observation statistics fixed: observations
    normalized, rewards not (one VecNormalize flag updates both); ``InputError`` otherwise."""
    from piezohyd_gym.agents.rl.policy_file import load_policy

    has_stats = load_policy(path).normalizer is not None
    if has_stats and (normalize is None or not normalize.get("norm_obs", True) or normalize.get("norm_reward", True)):
        raise InputError(
            f"{where}: --init-policy {path} normalizes its observations; the config must set "
            f'normalize: "dict(norm_obs=True, norm_reward=False)" (its statistics are kept fixed), got {normalize!r}'
        )
    if not has_stats and normalize is not None:
        raise InputError(f"{where}: --init-policy {path} sees raw observations; the config must not normalize")


def _check_algo_and_wrapper(loaded: Any, path: Path, algo: str, env_wrapper: Any, where: str) -> None:
    from piezohyd_gym.agents.rl.zoo_config import env_wrapper_spec

    if algo not in FINETUNE_ALGOS:
        raise InputError(
            f"--init-policy starts a {' or '.join(a.upper() for a in FINETUNE_ALGOS)} actor, not {algo.upper()}"
        )
    if loaded.algo != algo:
        raise InputError(f"--init-policy {path}: a {loaded.algo.upper()} model, not {algo.upper()}")
    ours = env_wrapper_spec(env_wrapper, where)
    if loaded.env_wrapper != ours:
        raise InputError(
            f"--init-policy {path}: its env_wrapper {loaded.env_wrapper!r} differs from the config's {ours!r} "
            "(the actor must see the observations it was fitted on)"
        )


def check_start(cfg: Any, path: Path, where: str) -> None:
    """What can be checked of a fine-tuning's start before any env or model is built: the
    config's algorithm, ``normalize`` and ``env_wrapper`` (``cfg``, an
    :class:`~piezohyd_gym.agents.rl.zoo_config.AlgoConfig` with its track filled in) against the
    file ``path``; ``InputError`` naming both (the spaces and the layout are checked by
    :func:`init_actor`)."""
    from piezohyd_gym.agents.rl.policy_file import load_policy

    path = Path(path)
    check_normalize(cfg.normalize, path, where)
    _check_algo_and_wrapper(load_policy(path), path, cfg.algo, cfg.env_wrapper, f"{where}: env_wrapper")


def init_actor(model: Any, env: Any, path: Path, algo: str, env_wrapper: Any, where: str) -> None:
    """Load the actor of the safe model file ``path`` into the fresh ``model`` (its ``actor`` and
    ``actor_target``) and its observation statistics into ``env`` (a VecNormalize, frozen).  A file of another algorithm,
    env wrapper, observation or action space or network layout raises ``InputError`` naming
    both sides."""
    from piezohyd_gym.agents.rl.policy_file import load_policy

    path = Path(path)
    loaded = load_policy(path)
    _check_algo_and_wrapper(loaded, path, algo, env_wrapper, where)
    for name in ("observation_space", "action_space"):
        theirs, mine = getattr(loaded.policy, name), getattr(model.policy, name)
        if theirs.shape != mine.shape or not (
            np.array_equal(theirs.low, mine.low) and np.array_equal(theirs.high, mine.high)
        ):
            raise InputError(f"--init-policy {path}: its {name} {theirs} differs from the training env's {mine}")
    theirs = {k: loaded.spec["policy_kwargs"].get(k) for k in ("net_arch", "activation_fn")}
    params = model.policy._get_constructor_parameters()
    mine = {"net_arch": list(params["net_arch"]), "activation_fn": params["activation_fn"].__name__}
    if theirs != mine:  # an activation has no weights: load_state_dict would not see it differ
        raise InputError(f"--init-policy {path}: its actor's {theirs} differs from the config's policy_kwargs {mine}")
    state = loaded.policy.actor.state_dict()
    try:
        model.policy.actor.load_state_dict(state, strict=True)
        model.policy.actor_target.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise InputError(
            f"--init-policy {path}: its actor does not fit the config's policy_kwargs "
            f"({loaded.spec['policy_kwargs'].get('net_arch')!r} in the file): {str(exc).splitlines()[0]}"
        ) from None
    if loaded.normalizer is not None:
        rms = env.obs_rms
        rms.mean = loaded.normalizer.obs_rms.mean.copy()
        rms.var = loaded.normalizer.obs_rms.var.copy()
        rms.count = loaded.normalizer.obs_rms.count
        env.clip_obs, env.epsilon = loaded.normalizer.clip_obs, loaded.normalizer.epsilon
        env.training = False  # the statistics stay the actor's


def anchor_actor(model: Any, path: Path, alpha: float) -> None:
    """Make TD3's actor loss ``-lambda Q1(s, pi(s)) + |pi(s) - pi_0(s)|^2``, ``lambda = alpha /
    mean |Q1|`` (detached, per batch), ``pi_0`` the actor of the safe file ``path`` (frozen).

    TD3's ``train`` computes its actor loss as ``-critic.q1_forward(s, actor(s)).mean()`` and
    uses ``q1_forward`` for nothing else; this replaces the critic's ``q1_forward`` (on this
    model only) by ``lambda Q1 - |a - pi_0(s)|^2``, which makes that loss TD3+BC's with the
    file's actor in place of the data's actions.  The critic's own loss and targets are
    untouched.  Not saved with the model: a resumed run calls it again (``piezohyd train``
    does, from its ``--init-policy``)."""
    import torch

    from piezohyd_gym.agents.rl.policy_file import load_policy

    if not (alpha > 0):
        raise InputError(f"--anchor-alpha must be > 0, got {alpha!r}")
    anchor = load_policy(path, device=str(model.device)).policy.actor  # on the replay data's device
    anchor.requires_grad_(False)
    critic = model.policy.critic
    q1 = type(critic).q1_forward.__get__(critic)

    def anchored_q1(obs, actions):
        q = q1(obs, actions)
        with torch.no_grad():
            lam = alpha / q.abs().mean().clamp_min(1e-8)
            a0 = anchor(obs)
        return lam * q - ((actions - a0) ** 2).sum(dim=1, keepdim=True)

    critic.q1_forward = anchored_q1


def init_record(path: Path) -> dict:
    """What a model's ``.json`` records of the file its actor started from: name and SHA-256."""
    import hashlib

    path = Path(path)
    return {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


class ActorWarmup(BaseCallback):
    """Hold the actor's weights fixed (no gradient) until ``steps`` environment steps, counted
    over all sub-envs as ``num_timesteps`` is; the critic trains meanwhile.  A resumed run past
    ``steps`` trains the actor from its start."""

    def __init__(self, steps: int):
        super().__init__()
        self.steps = int(steps)
        self.frozen = False

    def _set(self, frozen: bool) -> None:
        for p in self.model.actor.parameters():
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        self._set(self.model.num_timesteps < self.steps)

    def _on_step(self) -> bool:
        if self.frozen and self.model.num_timesteps >= self.steps:
            self._set(False)
        return True

    def _on_training_end(self) -> None:
        self._set(False)
