# Grade a class across a Kubernetes cluster: an Indexed Job whose pod with completion index I
# grades shard I+1 of N with `python -m graders grade-dir CLASS --shard K/N`
# (graders/instructor/shards.py); Kubernetes runs and retries the pods, nothing else queues.
# N is `completions`, and SHARDS below must say the same number (edit them together). When the
# Job is complete, join the shards from the results volume:
#
#   python -m graders merge /results/shard-*-of-3.json --json /results/class.json
#
# The image holds the course checkout at /course with its .venv and bubblewrap (grade-dir
# refuses to grade without its sandbox, which needs user namespaces in the pod); the class
# folder and the results are one shared volume (a PersistentVolumeClaim every node can mount).
apiVersion: batch/v1
kind: Job
metadata:
  name: z2r-grade-shards
spec:
  completionMode: Indexed
  completions: 3
  parallelism: 3
  backoffLimit: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: grade-shard
          image: z2r-course:latest   # replace by your registry's image of the course
          workingDir: /course
          env:
            - name: SHARDS
              value: "3"             # the same number as completions
            - name: COURSE
              value: /course
            - name: CLASS
              value: /data/class
            - name: OUT
              value: /data/results
          command: ["/bin/bash", "-c"]
          args:
            - |
              set -euo pipefail
              # JOB_COMPLETION_INDEX is 0..completions-1; the shards are 1..N
              K=$(( ${JOB_COMPLETION_INDEX:?run as a pod of an Indexed Job} + 1 ))
              N="${SHARDS:?set SHARDS to the completions of the Job}"
              mkdir -p "$OUT"
              # run from the course checkout, never from the class folder; --resume: a
              # retried pod goes on from its shard's journal (a first run starts one)
              cd "$COURSE"
              exec "${PYTHON:-$COURSE/.venv/bin/python}" -m graders grade-dir "$CLASS" \
                  --shard "$K/$N" --resume --json "$OUT/shard-$K-of-$N.json" --workers 2
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: z2r-class   # holds class/ (the submissions) and results/
