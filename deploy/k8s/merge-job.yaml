# Joins the shards of the campaign of campaign-job.yaml into the whole campaign's CSV
# (/out/faults.csv on the claim) and summary (/out/faults.txt, and the pod's log). Apply it once
# the Indexed Job is complete:
#   kubectl wait --for=condition=complete job/rcaapf-faults --timeout=24h
#   kubectl apply -f deploy/k8s/merge-job.yaml
# The merge refuses, and writes nothing, when a shard is missing, unfinished or of another
# campaign, binary version, seed or settings; its message (in the pod's log) names the shard.
# Placeholders: image (as in campaign-job.yaml; it needs /bin/sh), and the campaign directory
# (/out/faults) and outputs if the campaign is another.
apiVersion: batch/v1
kind: Job
metadata:
  name: rcaapf-faults-merge
  labels:
    app.kubernetes.io/name: rcaapf
    app.kubernetes.io/component: merge
spec:
  completions: 1
  parallelism: 1
  backoffLimit: 2
  template:
    metadata:
      labels:
        app.kubernetes.io/name: rcaapf
        app.kubernetes.io/component: merge
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: REGISTRY/rcaapf:TAG
          command:
            - /bin/sh
            - -c
            - >-
              /usr/local/bin/rcaapf campaign merge /out/faults --csv /out/faults.csv
              > /out/faults.txt && cat /out/faults.txt
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
          volumeMounts:
            - name: out
              mountPath: /out
      volumes:
        - name: out
          persistentVolumeClaim:
            claimName: rcaapf-campaign
