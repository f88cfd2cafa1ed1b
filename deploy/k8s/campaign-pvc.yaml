# The claim the campaign's pods write their shards to and the merge reads them from, mounted at
# /out by campaign-job.yaml and merge-job.yaml. Kept apart from the Jobs so that deleting them
# (kubectl delete -f campaign-job.yaml) leaves the outputs.
# Placeholders: the size, and storageClassName: ReadWriteMany is needed when the pods may land on
# several nodes (NFS, CephFS, a cloud file store).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: rcaapf-campaign
spec:
  accessModes: ["ReadWriteMany"]
  # storageClassName: nfs-client
  resources:
    requests:
      storage: 1Gi
