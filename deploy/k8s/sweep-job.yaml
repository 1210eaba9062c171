# The friction-error sweep as a Kubernetes Indexed Job: one pod per shard, shard K =
# JOB_COMPLETION_INDEX of N = completions, each writing results-shard-K-of-N.csv to a
# shared volume; then the merge Job. Kubernetes has no job dependencies: apply the
# merge Job once the sweep is complete, e.g.
#
#   kubectl apply -f deploy/k8s/sweep-job.yaml            # the PVC and the sweep Job
#   kubectl wait --for=condition=complete --timeout=2h job/gateway-sweep
#   kubectl create job gateway-sweep-merge --image=servo-gateway:latest -- \
#     gateway sweep merge /results/friction-error
#   (or apply the commented Job at the end, with the volume)
#
# The image is assumed to hold the gateway binary on PATH and the repository's config/
# at /opt/servo-gateway/config (the spec's base is ../cicese-arm.toml beside it).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: gateway-sweep-results
spec:
  accessModes: ["ReadWriteMany"]     # every shard's pod writes its own file here
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: gateway-sweep
spec:
  completionMode: Indexed
  completions: 8                     # N shards; keep SHARDS below equal to it
  parallelism: 8
  backoffLimitPerIndex: 2            # a failed shard is retried alone (Kubernetes ≥ 1.29)
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: servo-gateway:latest
          env:
            - name: SHARDS
              value: "8"
          command: ["/bin/sh", "-c"]
          args:
            - exec gateway sweep /opt/servo-gateway/config/sweeps/friction-error.toml
              --out /results/friction-error --shard "${JOB_COMPLETION_INDEX}/${SHARDS}" --jobs 1
          resources:
            requests: { cpu: "1", memory: 256Mi }
            limits: { cpu: "1", memory: 512Mi }
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: gateway-sweep-results }
# ---
# apiVersion: batch/v1
# kind: Job
# metadata:
#   name: gateway-sweep-merge
# spec:
#   template:
#     spec:
#       restartPolicy: Never
#       containers:
#         - name: merge
#           image: servo-gateway:latest
#           command: ["gateway", "sweep", "merge", "/results/friction-error"]
#           volumeMounts:
#             - { name: results, mountPath: /results }
#       volumes:
#         - name: results
#           persistentVolumeClaim: { claimName: gateway-sweep-results }
