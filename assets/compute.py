"""What compute a training or rollout step asks for: a slot of the ``gpu`` pool.

- ``GPU_POOL``: Dagster concurrency pool of every step that trains or runs a policy (training,
  rollouts, learning curves). The instance holds its limit, ``dagster instance concurrency set
  gpu N`` (N: the GPUs of the machine); with no limit set (the default instance, ``make run``)
  pooled steps run side by side as before.
"""
from __future__ import annotations

GPU_POOL = "gpu"
