"""The ``piezohyd`` console script (:func:`piezohyd_gym.cli.main.main`): one module per subcommand."""
