"""Studies of the model: what the ``piezohyd`` subcommands ``calibrate``, ``reproduce``,
``accuracy`` and ``perf`` run.  The library (physics, envs, agents) never imports from here."""
