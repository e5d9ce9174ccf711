"""Layer 3: closed-loop rollouts and the §IV-D diagnostics, tables and figures. Imports ``common``,
``episodes`` and the simulator's pure task modules (``sim.task_config``, ``sim.stages``, ...); importing it
loads no MuJoCo (tests/test_layers.py), the rollouts drive the simulator they are given."""
