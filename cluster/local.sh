#!/usr/bin/env bash
# Start, stop or inspect a local Ray head for distirl: cluster/local.sh up|down|status [--dashboard]
#
# Ray binds its core services on every interface even when the node address is 127.0.0.1, so
# token authentication stays on (Ray writes ~/.ray/auth_token on first start). Do not disable it.
set -euo pipefail
cd "$(dirname "$0")/.."
RAY="${RAY:-.venv/bin/ray}"
export RAY_USAGE_STATS_ENABLED=0
STATE=".ray-local-head"
PORT="${DISTIRL_RAY_PORT:-6380}"
TMP="${DISTIRL_RAY_TMP:-/tmp/distirl-ray}"

case "${1:-status}" in
  up)
    dash=(--include-dashboard=false)
    if [[ "${2:-}" == "--dashboard" ]]; then dash=(--include-dashboard=true --dashboard-host=127.0.0.1); fi
    # The Jobs API needs the dashboard agent; `ray job submit` works when started with --dashboard.
    "$RAY" start --head --node-ip-address=127.0.0.1 --port="$PORT" --num-cpus="$(nproc)" "${dash[@]}" \
      --temp-dir="$TMP" --disable-usage-stats
    echo "127.0.0.1:$PORT" > "$STATE"
    echo "Ray head up at 127.0.0.1:$PORT; train on it with: python launch.py --address 127.0.0.1:$PORT"
    ;;
  down)
    # Stop only the head this script started (its processes name its temp dir): `ray stop` would
    # stop every Ray process on the machine, other users' and tests' included.
    if [[ -f "$STATE" ]]; then
      pkill -TERM -f -- "$TMP" || true
      for _ in $(seq 20); do pgrep -f -- "$TMP" >/dev/null || break; sleep 0.5; done
      pkill -KILL -f -- "$TMP" || true
      rm -f "$STATE"
    else
      echo "no head started by cluster/local.sh"
    fi
    ;;
  status)
    if [[ -f "$STATE" ]]; then "$RAY" status --address "$(cat "$STATE")"; else echo "down"; fi
    ;;
  *)
    echo "usage: cluster/local.sh up [--dashboard] | down | status" >&2
    exit 2
    ;;
esac
