"""What compute a training or rollout step asks for: a slot of the ``gpu`` pool, and one GPU on a cluster.

- ``GPU_POOL``: Dagster concurrency pool of every step that trains or runs a policy (training,
  rollouts, learning curves). The instance holds its limit, ``dagster instance concurrency set
  gpu N`` (N: the GPUs of the machine); with no limit set (the default instance, ``make run``)
  pooled steps run side by side as before.
- ``GPU_K8S_CONFIG``: the ``dagster-k8s/config`` op tag of those steps. Under the
  ``k8s_job_executor`` (``TACIT_EXECUTOR=k8s``, docs/scaling.md) each step, so each
  policy x seed partition of ``<task>/policy``, runs as its own Kubernetes Job whose container
  requests and is limited to one ``nvidia.com/gpu``. The executor, image, volumes and the shared
  data volume come from the deployment (deploy/k8s/), not from here.
"""
from __future__ import annotations

GPU_POOL = "gpu"
GPU_RESOURCE = "nvidia.com/gpu"  # the extended resource of NVIDIA's Kubernetes device plugin
GPUS_PER_STEP = 1
# host resources of one training/rollout pod: one rollout worker per core and the replay buffer in memory
STEP_CPU_REQUEST = "4"
STEP_MEMORY_REQUEST = "16Gi"
STEP_MEMORY_LIMIT = "32Gi"

GPU_K8S_CONFIG = {
    "container_config": {
        "resources": {
            "requests": {"cpu": STEP_CPU_REQUEST, "memory": STEP_MEMORY_REQUEST, GPU_RESOURCE: str(GPUS_PER_STEP)},
            "limits": {"memory": STEP_MEMORY_LIMIT, GPU_RESOURCE: str(GPUS_PER_STEP)},
        },
    },
}
GPU_STEP_TAGS = {"dagster-k8s/config": GPU_K8S_CONFIG}
