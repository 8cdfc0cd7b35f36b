# crane-rl workers as a Kubernetes Job: `parallelism` identical pods run the same command
# against one study in PostgreSQL; the database hands out the trials, and a pod that dies
# loses only its current trial (failed after the heartbeat grace period and re-queued).
#
#   kubectl create secret generic crane-rl-db \
#     --from-literal=url='postgresql://crane@postgres.default.svc:5432/crane' \
#     --from-literal=password='...'
#   kubectl apply -f deploy/k8s-workers.yaml
#
# The volume `crane-rl-work` (ReadWriteMany: NFS, CephFS, EFS, ...) holds a checkout of this
# repository (its configs) and receives the run folders, at the same path in every pod;
# `crane-rl report` reads them from there.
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
          image: ghcr.io/your-org/crane-rl:latest   # the binary built from this repository
          workingDir: /srv/crane-rl
          command: ["crane-rl"]
          args:
            - tune
            - --config=configs/tune/crane-beta.toml
            - --trials=100
            - --storage=$(CRANE_RL_STORAGE)
            - --study=crane-beta
            - --out=runs/tune-crane-beta
          # For a sweep enqueued by `crane-rl eval --storage ... --study NAME`:
          #   args: [worker, --storage=$(CRANE_RL_STORAGE), --study=NAME, --jobs=1]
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
            - { name: work, mountPath: /srv/crane-rl }
      volumes:
        - name: work
          persistentVolumeClaim: { claimName: crane-rl-work }
