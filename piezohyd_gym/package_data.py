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
=============================  ==============================  =====================================

Outputs: every command writes under ``./results`` of the current working directory (or
its ``--results DIR``), a ``--quick`` run under ``./results/quick``; nothing is ever written
into the installed package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = [
    "CONFIGS_PACKAGE",
    "MODELS_PACKAGE",
    "CURVES_PACKAGE",
    "shipped_dir",
    "shipped_config",
    "shipped_models_dir",
    "shipped_curves_dir",
    "default_results_dir",
]

CONFIGS_PACKAGE = "piezohyd_gym.configs"
MODELS_PACKAGE = "piezohyd_gym.models"
CURVES_PACKAGE = "piezohyd_gym.learning_curves"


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
