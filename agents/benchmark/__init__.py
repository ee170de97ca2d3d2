"""The control benchmark: every controller on the same held-out episodes.

``run`` runs the controllers, ``report`` writes the tables and plots, ``generalization`` the
conditions outside the training distribution, ``compare`` compares a run with the published
tables; the command line is ``piezohyd benchmark`` (:mod:`piezohyd_gym.cli.benchmark`)::

    from piezohyd_gym.agents.benchmark import run_benchmark, default_controllers
"""

from piezohyd_gym.agents.benchmark.run import BenchmarkResult, default_controllers, run_benchmark

__all__ = ["BenchmarkResult", "default_controllers", "run_benchmark"]
