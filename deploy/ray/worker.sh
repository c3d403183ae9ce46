#!/usr/bin/env bash
# Join a machine to a LatticeTwin site's Ray cluster (see README.md).
#
#   deploy/ray/worker.sh <head-lan-ip> <this-machine-lan-ip> [num-cpus]
#
# Needs the same Ray and Python environment as the head (the repository's .venv) and, when
# the head runs with token auth, the same RAY_AUTH_TOKEN (or RAY_AUTH_TOKEN_PATH).
set -euo pipefail

HEAD_IP="${1:?usage: worker.sh <head-lan-ip> <this-lan-ip> [num-cpus]}"
NODE_IP="${2:?usage: worker.sh <head-lan-ip> <this-lan-ip> [num-cpus]}"
NUM_CPUS="${3:-$(nproc)}"
PORT="${RAY_PORT:-6379}"
OBJECT_STORE_BYTES="${RAY_OBJECT_STORE_BYTES:-1000000000}"
MIN_WORKER_PORT="${RAY_MIN_WORKER_PORT:-10002}"
MAX_WORKER_PORT="${RAY_MAX_WORKER_PORT:-10999}"

export RAY_USAGE_STATS_ENABLED=0
[ -f "$HOME/ray_bootstrap_config.yaml" ] || echo '{}' > "$HOME/ray_bootstrap_config.yaml"

exec ray start \
  --address="$HEAD_IP:$PORT" \
  --node-ip-address="$NODE_IP" \
  --num-cpus="$NUM_CPUS" \
  --object-store-memory="$OBJECT_STORE_BYTES" \
  --min-worker-port="$MIN_WORKER_PORT" --max-worker-port="$MAX_WORKER_PORT" \
  --disable-usage-stats \
  --block
