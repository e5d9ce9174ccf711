# The shared data root (TACIT_DATA_ROOT=/data in every pod): raw demonstrations, labels, training
# sets, checkpoints, rollouts, reports. ReadWriteMany because training and rollout pods of
# different partitions run on different nodes at once; pick a storage class that offers it (NFS,
# CephFS, a cloud file store). Not applied to a cluster here.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: tacit-data
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 200Gi
