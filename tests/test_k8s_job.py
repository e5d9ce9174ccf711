"""Kubernetes, without a cluster: the Job that dagster-k8s creates for one step of a run,
built from deploy/k8s/values.yaml and the asset's ``dagster-k8s/config`` tag with dagster-k8s's own
functions, in the order its step handler (``K8sStepHandler.launch_step``) calls them."""
from __future__ import annotations

import base64
import zlib
from pathlib import Path

import dagster as dg
import pytest
import yaml
from dagster._core.definitions.reconstruct import ReconstructableRepository
from dagster._grpc.types import ExecuteStepArgs
from dagster._serdes import deserialize_value
from dagster_k8s.container_context import K8sContainerContext
from dagster_k8s.job import (
    DagsterK8sJobConfig,
    construct_dagster_k8s_job,
    get_k8s_job_name,
    get_user_defined_k8s_config,
)

from assets.compute import GPU_RESOURCE, GPUS_PER_STEP
from assets.definitions import EXECUTOR_ENV, executor_for

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "k8s"
RUN_ID = "0b7c4d1e-3f2a-4e5b-9c8d-7a6f5e4d3c2b"  # one run of partition tacit|1
NAMESPACE = "tacit"
# what the chart renders around the run launcher for release "tacit" (inputs only; not read from a cluster)
CHART_DAGSTER_HOME = "/opt/dagster/dagster_home"
CHART_INSTANCE_CONFIG_MAP = "tacit-instance"
CHART_POSTGRES_SECRET = "dagster-postgresql-secret"


def _deployment() -> dict:
    return yaml.safe_load((DEPLOY / "values.yaml").read_text())["dagster-user-deployments"]["deployments"][0]


def _image(d: dict) -> str:
    return f"{d['image']['repository']}:{d['image']['tag']}"


def step_job(key: dg.AssetKey):
    """The V1Job of the step that materialises ``key`` in run RUN_ID, and its ExecuteStepArgs."""
    from assets.definitions import defs

    d = _deployment()
    # includeConfigInLaunchedRuns: the chart hands the deployment's image, env and volumes to launched runs
    origin = ReconstructableRepository.for_module(
        "assets.definitions", "defs", str(ROOT), container_image=_image(d),
        container_context={"k8s": {"env": d["env"], "volumes": d["volumes"], "volume_mounts": d["volumeMounts"],
                                   "namespace": NAMESPACE}},
    ).get_reconstructable_job("__ASSET_JOB").get_python_origin()
    step_key = "__".join(key.path)
    args = ExecuteStepArgs(job_origin=origin, run_id=RUN_ID, step_keys_to_execute=[step_key])
    run_context = K8sContainerContext.create_from_config(origin.repository_origin.container_context)
    step_tags = defs.get_assets_def(key).op.tags
    context = run_context.merge(K8sContainerContext(run_k8s_config=get_user_defined_k8s_config(step_tags)))
    job_config = DagsterK8sJobConfig(job_image=origin.repository_origin.container_image,
                                     dagster_home=CHART_DAGSTER_HOME, instance_config_map=CHART_INSTANCE_CONFIG_MAP,
                                     postgres_password_secret=CHART_POSTGRES_SECRET)
    name = f"dagster-step-{get_k8s_job_name(RUN_ID, step_key)}"
    job = construct_dagster_k8s_job(
        job_config, args.get_command_args(skip_serialized_namedtuple=True), name,
        user_defined_k8s_config=context.run_k8s_config, pod_name=name, component="step_worker",
        labels={"dagster/op": step_key, "dagster/run-id": RUN_ID},
        env_vars=[*args.get_command_env(), {"name": "DAGSTER_RUN_STEP_KEY", "value": step_key}])
    return job, args


def test_training_step_job_has_one_gpu_the_image_and_the_execute_step_command():
    job, args = step_job(dg.AssetKey(["ball", "policy"]))
    pod = job.spec.template.spec
    (container,) = pod.containers
    assert container.resources.limits[GPU_RESOURCE] == str(GPUS_PER_STEP) == "1"
    assert container.resources.requests[GPU_RESOURCE] == "1"
    assert container.image == _image(_deployment()) == "registry.example.com/tacit-pipeline:0.1.0"
    assert container.args == ["dagster", "api", "execute_step"]
    env = {e.name: e.value for e in container.env}
    sent = deserialize_value(zlib.decompress(base64.b64decode(env["DAGSTER_COMPRESSED_EXECUTE_STEP_ARGS"])).decode(),
                             ExecuteStepArgs)
    assert sent.step_keys_to_execute == ["ball__policy"] and sent.run_id == RUN_ID
    assert sent.job_origin.repository_origin.code_pointer.module == "assets.definitions"
    # the step pods run under the k8s executor and share the data root on the claim of data-pvc.yaml
    assert env[EXECUTOR_ENV] == "k8s" and env["TACIT_DATA_ROOT"] == "/data"
    (mount,) = container.volume_mounts
    assert mount.mount_path == "/data"
    (volume,) = [v for v in pod.volumes if v.name == mount.name]
    pvc = yaml.safe_load((DEPLOY / "data-pvc.yaml").read_text())
    assert volume.persistent_volume_claim.claim_name == pvc["metadata"]["name"]
    assert pvc["spec"]["accessModes"] == ["ReadWriteMany"]  # pods of several partitions on several nodes


def test_rollouts_ask_for_a_gpu_and_simulation_does_not():
    rollout, _ = step_job(dg.AssetKey(["ball", "rollouts"]))
    assert rollout.spec.template.spec.containers[0].resources.limits[GPU_RESOURCE] == "1"
    raw, _ = step_job(dg.AssetKey(["ball", "raw_demonstrations"]))
    resources = raw.spec.template.spec.containers[0].resources
    assert not (resources and resources.limits and GPU_RESOURCE in resources.limits)


def test_executor_choice():
    assert executor_for("in_process") is dg.in_process_executor
    assert executor_for("k8s").name == "k8s"
    with pytest.raises(ValueError, match=f"{EXECUTOR_ENV}='slurm': expected one of in_process, k8s"):
        executor_for("slurm")
