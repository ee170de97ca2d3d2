"""Target openings for the microjet: random pulse trains and user-given sequences.

A :class:`PulseTrain` is a periodic pulse between two opening levels with raised-cosine
edges.  With ``u = (f t + phase) mod 1`` the position in the period, ``e`` the edge time
fraction and ``D`` the duty cycle (from the start of the rising edge to the start of the
falling edge)::

    s(u) = rc(u / e)              for 0 <= u < e          (rising edge)
         = 1                      for e <= u < D          (high plateau)
         = 1 - rc((u - D) / e)    for D <= u < D + e      (falling edge)
         = 0                      for D + e <= u < 1      (low plateau)
    target(t) = low + (high - low) s(u),      rc(z) = (1 - cos(pi z)) / 2

The edge fraction is limited to ``min(e, D, 1 - D)`` so the edges fit in the period.

:func:`sample_pulse_train` draws one train from a :class:`numpy.random.Generator`, always
six uniform draws in the fixed order frequency, duty, low, high, edge, phase: the draws
do not depend on the episode length, so the same seed gives the same train whatever the
length.  Everything here is pure; nothing holds a generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "TargetConfig",
    "PulseTrain",
    "sample_pulse_train",
    "pulse_train_samples",
    "generate_targets",
    "prepare_user_target",
]


def _check_range(name: str, rng, lo_ok: float, hi_ok: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) of numbers, got {rng!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {rng!r}")
    if not lo <= hi:
        raise ValueError(f"{name} must have low <= high, got {rng!r}")
    if lo < lo_ok or hi > hi_ok:
        raise ValueError(f"{name} must lie within [{lo_ok}, {hi_ok}], got {rng!r}")
    return lo, hi


@dataclass(frozen=True)
class TargetConfig:
    """Ranges of the uniform distributions of the pulse-train parameters."""

    frequency_range_hz: tuple[float, float] = (100.0, 1000.0)  # [Hz]
    duty_range: tuple[float, float] = (0.2, 0.8)  # [-] of the period
    low_range: tuple[float, float] = (0.0, 0.4)  # [-] opening
    high_range: tuple[float, float] = (0.6, 1.0)  # [-] opening
    edge_range: tuple[float, float] = (0.02, 0.2)  # [-] edge time as a fraction of the period

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "frequency_range_hz",
            _check_range("target_frequency_range", self.frequency_range_hz, 1e-300, math.inf),
        )
        object.__setattr__(self, "duty_range", _check_range("target_duty_range", self.duty_range, 0.0, 1.0))
        object.__setattr__(self, "low_range", _check_range("target_low_range", self.low_range, 0.0, 1.0))
        object.__setattr__(self, "high_range", _check_range("target_high_range", self.high_range, 0.0, 1.0))
        object.__setattr__(self, "edge_range", _check_range("target_edge_range", self.edge_range, 0.0, 0.5))


@dataclass(frozen=True)
class PulseTrain:
    """One pulse train (see the module docstring)."""

    frequency_hz: float
    duty: float
    low: float
    high: float
    edge_fraction: float
    phase: float  # [-] fraction of a period, in [0, 1)


def sample_pulse_train(rng: np.random.Generator, config: TargetConfig = TargetConfig()) -> PulseTrain:
    """Draw a pulse train: six uniform draws, in the order of :class:`PulseTrain`'s fields."""
    f = rng.uniform(*config.frequency_range_hz)
    duty = rng.uniform(*config.duty_range)
    low = rng.uniform(*config.low_range)
    high = rng.uniform(*config.high_range)
    edge = rng.uniform(*config.edge_range)
    phase = rng.uniform(0.0, 1.0)
    return PulseTrain(float(f), float(duty), float(low), float(high), float(edge), float(phase))


def pulse_train_samples(train: PulseTrain, n_samples: int, dt: float) -> np.ndarray:
    """Samples ``target(k dt)``, ``k = 0 .. n_samples - 1``, of a pulse train (float64)."""
    t = np.arange(n_samples) * dt
    u = np.mod(t * train.frequency_hz + train.phase, 1.0)
    d = train.duty
    e = min(train.edge_fraction, d, 1.0 - d)
    if e > 0.0:
        rise = 0.5 * (1.0 - np.cos(np.pi * np.clip(u / e, 0.0, 1.0)))
        fall = 0.5 * (1.0 + np.cos(np.pi * np.clip((u - d) / e, 0.0, 1.0)))
    else:
        rise = np.ones_like(u)
        fall = np.zeros_like(u)
    s = np.where(u < e, rise, np.where(u < d, 1.0, np.where(u < d + e, fall, 0.0)))
    return np.clip(train.low + (train.high - train.low) * s, 0.0, 1.0)


def generate_targets(
    rng: np.random.Generator, n_samples: int, dt: float, config: TargetConfig = TargetConfig()
) -> tuple[np.ndarray, PulseTrain]:
    """Draw a pulse train from ``rng`` and sample it: ``(targets (n_samples,), train)``."""
    train = sample_pulse_train(rng, config)
    return pulse_train_samples(train, n_samples, dt), train


def prepare_user_target(target, n_samples: int) -> np.ndarray:
    """Validate a user target sequence and fit it to ``n_samples`` samples.

    The sequence must be 1-D, non-empty, finite and within [0, 1].  Sample ``k`` is the
    target at step ``k`` (time ``k dt``; sample 0 is the target at reset).  A longer
    sequence is cut; a shorter one is **held at its last value**.
    """
    a = np.asarray(target, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"target must be a 1-D sequence, got shape {a.shape}")
    if a.size == 0:
        raise ValueError("target must not be empty")
    if not np.all(np.isfinite(a)):
        raise ValueError("target contains NaN or infinite values")
    if a.min() < 0.0 or a.max() > 1.0:
        raise ValueError(f"target values must lie in [0, 1], got min {a.min():.6g} and max {a.max():.6g}")
    if a.size >= n_samples:
        return a[:n_samples].copy()
    out = np.empty(n_samples)
    out[: a.size] = a
    out[a.size :] = a[-1]
    return out
