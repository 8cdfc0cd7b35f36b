# crane-rl workers as a Kubernetes Job: `parallelism` identical pods run the same command
# against one study in PostgreSQL; the database hands out the trials, and a pod that dies
# loses only its current trial (failed after the heartbeat grace period and re-queued).
#
#   kubectl create secret generic crane-rl-db \
#     --from-literal=url='postgresql://crane@postgres.default.svc:5432/crane' \
#     --from-literal=password='...'
#   kubectl apply -f deploy/k8s-workers.yaml
#
# No shared volume is needed. The image holds the binary and this repository's configs (at
# /srv/crane-rl); each pod writes only to its own scratch volume (emptyDir).
# - Tuning: the study holds everything the tuner reads; trial folders stay in the pod.
# - A sweep: enqueue it from any machine with the files in the study, then start the Job
#   with the worker command below; the pods store each finished run in the study, and the
#   same `eval` command, run again where it was started, fetches them and writes the summary:
#     crane-rl eval --config configs/lunar-kumaraswamy.toml --seeds 10 --jobs 0 \
#       --artifacts study --storage "$URL" --study sweep-lunar-kum --out sweeps/lunar-kum
apiVersion: batch/v1
kind: Job
metadata:
  name: crane-rl-tune-crane-beta
spec:
  parallelism: 16
  completions: 16
  backoffLimit: 32
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: worker
          image: ghcr.io/your-org/crane-rl:latest   # the binary and configs/ of this repository
          workingDir: /srv/crane-rl
          command: ["crane-rl"]
          args:
            - tune
            - --config=configs/tune/crane-beta.toml
            - --trials=100
            - --storage=$(CRANE_RL_STORAGE)
            - --study=crane-beta
            - --out=/scratch/tune-crane-beta
          # For a sweep enqueued with `--artifacts study`:
          #   args: [worker, --storage=$(CRANE_RL_STORAGE), --study=sweep-lunar-kum, --jobs=1,
          #          --workdir=/scratch/runs]
          env:
            - name: CRANE_RL_STORAGE
              valueFrom: { secretKeyRef: { name: crane-rl-db, key: url } }
            - name: PGPASSWORD
              valueFrom: { secretKeyRef: { name: crane-rl-db, key: password } }
            - name: RAYON_NUM_THREADS
              value: "1"
          resources:
            requests: { cpu: "1", memory: 2Gi }
            limits: { cpu: "1", memory: 2Gi }
          volumeMounts:
            - { name: scratch, mountPath: /scratch }
      volumes:
        - name: scratch
          emptyDir: {}
