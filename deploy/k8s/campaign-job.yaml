# An rcaapf campaign as a Kubernetes Indexed Job: pod K of N flies shard K of N
# (rcaapf reads K from JOB_COMPLETION_INDEX, which Kubernetes sets in every pod of an Indexed
# Job, and N from RCAAPF_SHARD_COUNT) into the shared PersistentVolumeClaim of
# campaign-pvc.yaml, one directory per campaign. merge-job.yaml joins the shards once this Job
# is complete.
#
# Placeholders, to set before `kubectl apply -f`:
#   image         REGISTRY/rcaapf:TAG, an image holding the rcaapf binary at /usr/local/bin/rcaapf
#                 (docs/campaigns.md, "Running on Kubernetes", shows one way to build it)
#   completions   N, the number of shards; RCAAPF_SHARD_COUNT must be the same N
#   parallelism   pods flying at once
#   command       the campaign (faults or table1), --runs, --seed and any other campaign flags;
#                 the merge reads them from the shards' manifests. Keep --csv /out/CAMPAIGN/.
#   CPUs          resources and RAYON_NUM_THREADS (rcaapf's worker threads), the same count
# A pod stopped part-way (evicted, node lost) is started again with the same index and resumes
# its shard from the files on the claim: it flies only the jobs they lack.
apiVersion: batch/v1
kind: Job
metadata:
  name: rcaapf-faults
  labels:
    app.kubernetes.io/name: rcaapf
    app.kubernetes.io/component: campaign
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 4
  backoffLimit: 32
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rcaapf
        app.kubernetes.io/component: campaign
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: REGISTRY/rcaapf:TAG
          command:
            - /usr/local/bin/rcaapf
            - campaign
            - faults
            - --quiet
            - --runs
            - "400"
            - --seed
            - "7"
            - --csv
            - /out/faults/
          env:
            - name: RCAAPF_SHARD_COUNT
              value: "16"
            # rcaapf's worker threads: the pod's CPUs.
            - name: RAYON_NUM_THREADS
              value: "2"
          resources:
            requests:
              cpu: "2"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          volumeMounts:
            - name: out
              mountPath: /out
      volumes:
        - name: out
          persistentVolumeClaim:
            claimName: rcaapf-campaign
