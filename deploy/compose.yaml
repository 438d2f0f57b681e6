# One coordinator and N workers on one host or a swarm:
#   head -c 32 /dev/urandom | base64 > client.token; chmod 600 client.token
#   head -c 32 /dev/urandom | base64 > worker.token; chmod 600 worker.token
#   docker compose -f deploy/compose.yaml up --scale worker=4
services:
  coordinator:
    build:
      context: ..
      dockerfile: deploy/container/Containerfile
    image: metrofarm
    command: ["metrofarm-coordinator", "--listen", "0.0.0.0:7878",
              "--data-dir", "/var/lib/metrofarm/data",
              "--token-file", "/run/secrets/client_token",
              "--worker-token-file", "/run/secrets/worker_token"]
    ports:
      - "7878:7878"
    volumes:
      - metrofarm-data:/var/lib/metrofarm/data
    secrets:
      - client_token
      - worker_token
    restart: unless-stopped
  worker:
    image: metrofarm
    command: ["metrofarm-worker", "--coordinator", "coordinator:7878",
              "--token-file", "/run/secrets/worker_token"]
    depends_on:
      - coordinator
    secrets:
      - worker_token
    stop_signal: SIGTERM
    stop_grace_period: 15s
    restart: unless-stopped
    deploy:
      replicas: 2
volumes:
  metrofarm-data: {}
secrets:
  client_token:
    file: ../client.token
  worker_token:
    file: ../worker.token
