"""The ``piezohyd`` command line: flags generated from the argument dataclasses, Ctrl-C handling."""

from __future__ import annotations

import argparse
import importlib.util
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from piezohyd_gym.cli import _common
from piezohyd_gym.cli import reproduce as cli_reproduce
from piezohyd_gym.cli._dataclass_args import add_arguments, from_namespace
from piezohyd_gym.cli.main import COMMANDS, build_parser, main

HAS_RL = all(importlib.util.find_spec(m) is not None for m in _common.RL_MODULES)
HAS_OPTUNA = importlib.util.find_spec("optuna") is not None

TINY = """\
PiezoHydraulic-v0:
  n_timesteps: 512
  policy: 'MlpPolicy'
  n_envs: 2
  normalize: false
  env_kwargs: {max_episode_steps: 150}
  n_steps: 32
  batch_size: 64
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
"""


# ------------------------------------------------------------------ dataclass flags
def _pair(text: str) -> tuple[str, int]:
    key, _, value = text.partition("=")
    if not value:
        raise ValueError(f"expected K=N, got {text!r}")
    return key, int(value)


@dataclass
class _Args:
    n: int = field(default=3, metadata={"help": "a number (default %(default)s)"})
    path: Path | None = field(default=None, metadata={"help": "a path"})
    mode: str = field(default="a", metadata={"help": "a mode", "choices": ("a", "b")})
    pairs: dict = field(
        default_factory=dict, metadata={"help": "K=N, repeatable", "flag": "--pair", "type": _pair, "append": True}
    )
    fast: bool = field(default=True, metadata={"help": "slow", "flag": "--slow"})
    hidden: int = 7  # no help: not a flag


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="x", exit_on_error=False)
    add_arguments(p, _Args)
    return p


def test_a_dataclass_becomes_flags_and_back():
    p = _parser()
    assert from_namespace(_Args, p.parse_args([])) == _Args()
    a = from_namespace(
        _Args,
        p.parse_args(["--n", "5", "--path", "d", "--mode", "b", "--pair", "k=1", "--pair", "j=2", "--slow"]),
        hidden=8,
    )
    assert a == _Args(n=5, path=Path("d"), mode="b", pairs={"k": 1, "j": 2}, fast=False, hidden=8)
    assert "a number (default 3)" in p.format_help() and "--hidden" not in p.format_help()
    with pytest.raises(argparse.ArgumentError, match="^argument --pair: expected K=N, got 'k'$"):
        p.parse_args(["--pair", "k"])  # the reader's ValueError, its message kept
    with pytest.raises(argparse.ArgumentError, match="invalid choice: 'c'"):
        p.parse_args(["--mode", "c"])


def test_every_subcommand_has_its_module_and_help():
    ap = build_parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    assert list(sub.choices) == [m.__name__.rsplit(".", 1)[-1] for m in COMMANDS]
    for name, parser in sub.choices.items():
        assert parser.format_help(), name


# ------------------------------------------------------------------------- Ctrl-C
def test_interrupted_prints_one_line_and_returns_130(capsys):
    assert _common.interrupted("train", "rerun the same command") == 130
    assert capsys.readouterr().err == "piezohyd train: interrupted; rerun the same command\n"
    assert _common.interrupted("perf") == 130
    assert capsys.readouterr().err == "piezohyd perf: interrupted\n"


def test_a_ctrl_c_no_subcommand_reports_is_one_line_and_130(tmp_path, monkeypatch, capsys):
    def ctrl_c(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_reproduce, "reproduce", ctrl_c)
    assert main(["reproduce", "--quick", "--results", str(tmp_path)]) == 130
    out = capsys.readouterr()
    assert out.err == "piezohyd reproduce: interrupted\n" and out.out == ""


@pytest.mark.skipif(not (HAS_RL and HAS_OPTUNA), reason="needs the [rl] extra")
def test_ctrl_c_in_tune_is_one_line_and_130(tmp_path, monkeypatch, capsys):
    from piezohyd_gym.agents.hpo import tune as hpo_tune

    def ctrl_c(spec):
        raise KeyboardInterrupt

    monkeypatch.setattr(hpo_tune, "tune", ctrl_c)
    assert main(["tune", "--n-trials", "1", "--results", str(tmp_path)]) == 130
    assert capsys.readouterr().err == (
        "piezohyd tune: interrupted; the trial was queued again: rerun the same command to continue\n"
    )


@pytest.mark.skipif(not HAS_RL, reason="needs the [rl] extra")
def test_ctrl_c_in_train_says_where_it_stopped_and_the_rerun_resumes(tmp_path, monkeypatch, capsys):
    """A Ctrl-C mid-training (progress bar on): one line, rc 130; the rerun says first that it resumes."""
    from stable_baselines3.common.callbacks import BaseCallback

    from piezohyd_gym.agents.rl import train as rl_train

    class CtrlC(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 300:
                raise KeyboardInterrupt
            return True

    real = rl_train.train
    (tmp_path / "tiny.yml").write_text(TINY, encoding="utf-8")
    argv = [
        "train",
        "--config",
        str(tmp_path / "tiny.yml"),
        "--eval-freq",
        "0",
        "--checkpoint-freq",
        "128",
        "--log-dir",
        str(tmp_path / "run"),
        "--results",
        str(tmp_path / "res"),
    ]
    monkeypatch.setattr(rl_train, "train", lambda a, **kw: real(a, extra_callbacks=[CtrlC()], **kw))
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert re.fullmatch(
        r"piezohyd train: interrupted; 30\d steps done; last checkpoint \(256 steps\) in "
        + re.escape(str(tmp_path / "run" / "checkpoints"))
        + r": rerun the same command to resume from it\n",
        err,
    ), err
    assert "Traceback" not in err

    monkeypatch.setattr(rl_train, "train", real)
    assert main(argv + ["--no-progress-bar"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert (
        lines[0]
        == f"piezohyd train: resuming from checkpoint {tmp_path / 'run' / 'checkpoints' / 'step_0000000256'} at 256 steps"
    )
    assert "512 steps (resumed from 256)" in lines[-1]
