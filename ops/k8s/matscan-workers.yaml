# matscan workers on Kubernetes: a Deployment of stateless workers that dial
# out to the coordinator (no Service needed: workers are clients), each with
# the CURVE keys from a Secret. README "Running on many machines".
#
#   matscan keys generate --out worker            # worker.key, worker.pub
#   matscan keys allow --data /var/lib/matscan --pub worker.pub --name k8s-workers
#   kubectl create secret generic matscan-worker-keys \
#       --from-file=coordinator.pub=/var/lib/matscan/keys/coordinator.pub \
#       --from-file=worker.key=worker.key
#   kubectl apply -f ops/k8s/matscan-workers.yaml
#   kubectl scale deployment matscan-workers --replicas=12
#
# All replicas share one key (one allow-list entry; revoking it stops them
# all). The image is this repository built on Debian 12 (ops/setup, ops/build)
# with the binaries on PATH. Not run on a cluster here: the test checks only
# that the file parses and that every flag it passes exists.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: matscan-workers
  labels: {app: matscan-worker}
spec:
  replicas: 4
  selector:
    matchLabels: {app: matscan-worker}
  template:
    metadata:
      labels: {app: matscan-worker}
    spec:
      # SIGTERM: a worker hands its running tasks back (re-issued at once by
      # the coordinator) and exits well within this.
      terminationGracePeriodSeconds: 60
      # The key files are readable by the pod's group (defaultMode 0440).
      securityContext: {runAsUser: 1000, runAsGroup: 1000, fsGroup: 1000}
      containers:
        - name: worker
          image: matscan:0.1.0
          command: ["matscan-worker"]
          args:
            - "--coordinator"
            - "$(MATSCAN_COORDINATOR)"
            - "--slots"
            - "2"
            - "--cache-mb"
            - "2048"
            - "--cache-dir"
            - "/cache"
            - "--id"
            - "$(POD_NAME)"
          env:
            - name: MATSCAN_COORDINATOR
              value: "tcp://10.0.0.5:5600"
            - name: POD_NAME
              valueFrom: {fieldRef: {fieldPath: metadata.name}}
            - name: MATSCAN_SERVER_KEY
              value: /keys/coordinator.pub
            - name: MATSCAN_KEY
              value: /keys/worker.key
          resources:
            requests: {cpu: "2", memory: 3Gi}
            limits: {memory: 6Gi}
          volumeMounts:
            - {name: keys, mountPath: /keys, readOnly: true}
            - {name: cache, mountPath: /cache}
      volumes:
        - name: keys
          secret:
            secretName: matscan-worker-keys
            defaultMode: 0440
        - name: cache
          emptyDir: {sizeLimit: 3Gi}
