# Workers: scale with `kubectl scale deployment metrofarm-worker --replicas=N`.
# They hold no state; SIGTERM (pod deletion) sends their last deltas.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: metrofarm-worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app: metrofarm-worker
  template:
    metadata:
      labels:
        app: metrofarm-worker
    spec:
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
      containers:
        - name: worker
          image: metrofarm:latest
          args: ["metrofarm-worker", "--coordinator", "metrofarm-coordinator:7878",
                 "--token-file", "/etc/metrofarm/worker",
                 "--cache-dir", "/tmp/metrofarm-cache"]
          volumeMounts:
            - name: tokens
              mountPath: /etc/metrofarm
              readOnly: true
          resources:
            requests:
              cpu: "4"
              memory: 2Gi
      volumes:
        - name: tokens
          secret:
            secretName: metrofarm-tokens
            items:
              - key: worker
                path: worker
            defaultMode: 0400
