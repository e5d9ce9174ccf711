# Helm values for Dagster's official chart (chart "dagster", release "tacit"): README "Scaling out",
# shape 3. Not run on a cluster here: tests/test_k8s_job.py reads this file and builds, with
# dagster-k8s's own functions, the Kubernetes Job of one training step from it.
#
#   kubectl apply -f deploy/k8s/data-pvc.yaml
#   helm upgrade --install tacit dagster/dagster -f deploy/k8s/values.yaml
#   kubectl exec deploy/tacit-daemon -- dagster instance concurrency set gpu <GPUs in the cluster>
#
# What runs where: the webserver and the daemon as the chart deploys them; run storage in the chart's
# PostgreSQL; each run in a run-worker pod (K8sRunLauncher), which only orchestrates; each step in its
# own pod (k8s_job_executor, TACIT_EXECUTOR=k8s), so each policy x seed partition of <task>/policy and
# <task>/rollouts gets a pod with one nvidia.com/gpu (the step's dagster-k8s/config tag,
# assets/compute.py). Every pod mounts the data root from one ReadWriteMany volume.

dagster-user-deployments:
  enabled: true
  deployments:
    - name: tacit
      image:
        repository: registry.example.com/tacit-pipeline  # built from deploy/k8s/Dockerfile
        tag: "0.1.0"
        pullPolicy: IfNotPresent
      dagsterApiGrpcArgs: ["-m", "assets.definitions"]
      port: 3030
      env:
        - name: TACIT_EXECUTOR
          value: k8s
        - name: TACIT_DATA_ROOT
          value: /data
        - name: TACIT_REPORTS_DIR
          value: /data/reports
      volumes:
        - name: tacit-data
          persistentVolumeClaim:
            claimName: tacit-data
      volumeMounts:
        - name: tacit-data
          mountPath: /data
      # run-worker pods and (through them) step pods get this image, env and data volume
      includeConfigInLaunchedRuns:
        enabled: true

runLauncher:
  type: K8sRunLauncher

dagsterDaemon:
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator

postgresql:
  enabled: true  # the chart's PostgreSQL: run, event and schedule storage, and the gpu pool's slots
