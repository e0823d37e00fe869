#!/usr/bin/env bash
# Set up (scripts/install.sh, idempotent) and run the main job. For now that is the end-to-end
# smoke: env, agent and trainer node processes exchanging every liom_msgs type over DDS.
# Extra arguments go to liom-smoke, e.g. `bash scripts/main.sh --copies 10 --ticks 500`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install.sh"
venv=${LIOM_VENV:-$root/.venv}
exec "$venv/bin/liom-smoke" "$@"
