# The coordinator: one replica with its data folder on a persistent volume,
# reachable inside the cluster as metrofarm-coordinator:7878.
apiVersion: v1
kind: Service
metadata:
  name: metrofarm-coordinator
spec:
  selector:
    app: metrofarm-coordinator
  ports:
    - name: farm
      port: 7878
      targetPort: 7878
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: metrofarm-coordinator
spec:
  serviceName: metrofarm-coordinator
  replicas: 1
  selector:
    matchLabels:
      app: metrofarm-coordinator
  template:
    metadata:
      labels:
        app: metrofarm-coordinator
    spec:
      securityContext:
        runAsNonRoot: true
        fsGroup: 999
      containers:
        - name: coordinator
          image: metrofarm:latest
          args: ["metrofarm-coordinator", "--listen", "0.0.0.0:7878",
                 "--data-dir", "/var/lib/metrofarm/data",
                 "--token-file", "/etc/metrofarm/client",
                 "--worker-token-file", "/etc/metrofarm/worker"]
          ports:
            - containerPort: 7878
          volumeMounts:
            - name: data
              mountPath: /var/lib/metrofarm/data
            - name: tokens
              mountPath: /etc/metrofarm
              readOnly: true
          readinessProbe:
            tcpSocket:
              port: 7878
          resources:
            requests:
              cpu: "2"
              memory: 4Gi
      volumes:
        - name: tokens
          secret:
            secretName: metrofarm-tokens
            defaultMode: 0400
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 20Gi
