# A harness suite as a Kubernetes Indexed Job: one pod per shard, then the
# pod of index 0 merges all shards into the suite's reports.
#
#   kubectl apply -f deploy/k8s/indexed-job.yaml
#   kubectl wait --for=condition=complete --timeout=6h job/harness-waymax
#   (reports: /results/merged on the volume; gates.xml is JUnit)
#
# Conventions used (batch/v1 Job): spec.completionMode: Indexed gives each
# pod a completion index 0..completions-1 in the env var
# JOB_COMPLETION_INDEX (also the annotation
# batch.kubernetes.io/job-completion-index); a failed pod is replaced by one
# with the same index, so a lost shard reruns alone. harness reads
# JOB_COMPLETION_INDEX itself; the count is not in the pod's environment,
# so HARNESS_SHARD_COUNT must equal spec.completions (a test checks this file).
apiVersion: batch/v1
kind: Job
metadata:
  name: harness-waymax
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: harness
          # An image with the `harness` binary and the repository's suites/
          # at /opt/harness (build it from this repository).
          image: registry.example/harness:latest
          workingDir: /opt/harness
          resources:
            requests: { cpu: "2", memory: 4Gi }
          env:
            - name: HARNESS_SHARD_COUNT
              value: "8"
            - name: SUITE
              value: suites/waymax.yaml
          command:
            - sh
            - -c
            - |
              set -e
              RESULTS="${RESULTS:-/results}"
              harness run "$SUITE" --quiet --threads 2 --out "$RESULTS/shard-$JOB_COMPLETION_INDEX"
              if [ "$JOB_COMPLETION_INDEX" = 0 ]; then
                shards=""
                k=0
                while [ "$k" -lt "$HARNESS_SHARD_COUNT" ]; do shards="$shards $RESULTS/shard-$k"; k=$((k + 1)); done
                # Gates decide the exit code (1 = a gate failed).
                harness merge "$RESULTS/merged" $shards --wait 21600
              fi
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: harness-results   # ReadWriteMany, shared by all pods
