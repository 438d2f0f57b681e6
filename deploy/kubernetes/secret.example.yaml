# Replace both values (kubectl create secret generic metrofarm-tokens
#   --from-file=client=client.token --from-file=worker=worker.token).
apiVersion: v1
kind: Secret
metadata:
  name: metrofarm-tokens
type: Opaque
stringData:
  client: "replace-with-a-random-client-token"
  worker: "replace-with-a-random-worker-token"
