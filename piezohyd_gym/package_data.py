"""What the package carries (read with :mod:`importlib.resources`) and where commands write.

Shipped data (package data of the wheel; in the project, the top-level folders):

=============================  ==============================  =====================================
package                        project folder                  contents
=============================  ==============================  =====================================
``piezohyd_gym.configs``       ``configs/``                    ``actuator_*.toml`` parameter sets,
                                                               SB3 hyperparameters ``<algo>.yml``
``piezohyd_gym.models``        ``results/models/``             the shipped SB3 models (zip, VecNormalize
                                                               statistics, metadata json)
``piezohyd_gym.learning_curves`` ``results/learning_curves/``  their learning curves (csv)
``piezohyd_gym`` ``data/``     ``piezohyd_gym/data/``          ``paper_table2.csv`` (the measurements)
``piezohyd_gym.published``     ``results/benchmark/``          the published benchmark tables
                                                               (``benchmark.csv``, ``generalization.csv``)
=============================  ==============================  =====================================

Outputs: every command writes under ``./results`` of the current working directory (or
its ``--results DIR``), a ``--quick`` run under ``./results/quick``; except the benchmark,
whose full run writes ``./runs/benchmark/`` (``results/benchmark/`` is the published reference:
``piezohyd benchmark --update-reference`` replaces it).  Nothing is ever written into the
installed package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from piezohyd_gym._atomic import recover_dir_for_reading

__all__ = [
    "CONFIGS_PACKAGE",
    "MODELS_PACKAGE",
    "CURVES_PACKAGE",
    "shipped_dir",
    "shipped_config",
    "shipped_models_dir",
    "shipped_curves_dir",
    "default_results_dir",
    "PUBLISHED_PACKAGE",
    "published_benchmark_dir",
    "DEFAULT_BENCHMARK_RUNS",
]

CONFIGS_PACKAGE = "piezohyd_gym.configs"
MODELS_PACKAGE = "piezohyd_gym.models"
CURVES_PACKAGE = "piezohyd_gym.learning_curves"
PUBLISHED_PACKAGE = "piezohyd_gym.published"
#: where ``piezohyd benchmark`` writes its set by default (``<this>/benchmark/``): ignored by git,
#: so a run leaves the clone clean; ``--update-reference`` writes ``./results/benchmark/`` instead
DEFAULT_BENCHMARK_RUNS = Path("runs")


def shipped_dir(package: str) -> Path:
    """The folder of a data package as a filesystem path.

    The wheel installs plain files (not a zip), so the resource root is a real folder;
    SB3 and the benchmark open files inside it by path.
    """
    root = resources.files(package)
    path = Path(str(root))
    if not path.is_dir():  # pragma: no cover - a zipped install
        raise RuntimeError(f"package data {package!r} is not a folder on disk ({root!r}); install unzipped")
    return path


def shipped_config(filename: str) -> Path:
    """Path of a shipped config file, e.g. ``shipped_config("ppo.yml")``."""
    p = shipped_dir(CONFIGS_PACKAGE) / filename
    if not p.is_file():
        names = sorted(q.name for q in shipped_dir(CONFIGS_PACKAGE).iterdir() if q.suffix in (".yml", ".toml"))
        raise FileNotFoundError(f"no shipped config {filename!r}; shipped: {names}")
    return p


def shipped_models_dir() -> Path:
    """Folder of the shipped SB3 models (``results/models`` in the project)."""
    return shipped_dir(MODELS_PACKAGE)


def shipped_curves_dir() -> Path:
    """Folder of the shipped models' learning curves (``results/learning_curves`` in the project)."""
    return shipped_dir(CURVES_PACKAGE)


def default_results_dir(quick: bool = False) -> Path:
    """``./results`` of the current working directory; ``./results/quick`` for a quick run."""
    return Path("results") / "quick" if quick else Path("results")


def published_benchmark_dir() -> Path | None:
    """Folder of the published benchmark tables, or ``None`` when there is none.

    In a source checkout (editable install): the project's ``results/benchmark/``.  From a
    wheel: the package data ``piezohyd_gym/published/`` (``benchmark.csv`` and
    ``generalization.csv``, copied from ``results/benchmark/`` at build time).
    """
    package = Path(__file__).resolve().parent
    repo = package.parent
    if (repo / "pyproject.toml").is_file():
        # a benchmark killed while publishing leaves its complete set beside the folder: put it in place
        published = recover_dir_for_reading(repo / "results" / "benchmark")
        if (published / "benchmark.csv").is_file():
            return published
    wheel = package / PUBLISHED_PACKAGE.rsplit(".", 1)[1]
    return wheel if (wheel / "benchmark.csv").is_file() else None
