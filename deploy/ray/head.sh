#!/usr/bin/env bash
# Start the Ray head of a LatticeTwin site's patch-training cluster (see README.md).
#
#   deploy/ray/head.sh <head-lan-ip> [num-cpus]
#
# Binds to the given address only, dashboard off, usage stats off. Workers join with
# deploy/ray/worker.sh <head-lan-ip> on their own machines.
set -euo pipefail

HEAD_IP="${1:?usage: head.sh <head-lan-ip> [num-cpus]}"
NUM_CPUS="${2:-$(nproc)}"
PORT="${RAY_PORT:-6379}"
OBJECT_STORE_BYTES="${RAY_OBJECT_STORE_BYTES:-1000000000}"   # 1 GB: patch tasks are small
MIN_WORKER_PORT="${RAY_MIN_WORKER_PORT:-10002}"
MAX_WORKER_PORT="${RAY_MAX_WORKER_PORT:-10999}"

export RAY_USAGE_STATS_ENABLED=0
# Ray's dashboard head reads this file before it checks usage stats; without it it probes
# cloud metadata addresses (169.254.169.254, metadata.google.internal).
[ -f "$HOME/ray_bootstrap_config.yaml" ] || echo '{}' > "$HOME/ray_bootstrap_config.yaml"

exec ray start --head \
  --node-ip-address="$HEAD_IP" \
  --port="$PORT" \
  --num-cpus="$NUM_CPUS" \
  --object-store-memory="$OBJECT_STORE_BYTES" \
  --min-worker-port="$MIN_WORKER_PORT" --max-worker-port="$MAX_WORKER_PORT" \
  --include-dashboard=false \
  --disable-usage-stats \
  --block
