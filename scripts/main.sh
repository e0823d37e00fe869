#!/usr/bin/env bash
# Set up (scripts/install.sh, idempotent) and run the main job: train LIOM and NOM on
# speaker-listener with the in-process trainer, then execute both through the ROS graph (env and
# agent nodes, local topics only) while a recorder writes a bag; print their returns and the bag.
# Extra arguments go to the main job, e.g. `bash scripts/main.sh --steps 200000 --episodes 50`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install.sh"
venv=${LIOM_VENV:-$root/.venv}
cd "$root"
exec "$venv/bin/python" -m liom_trainer.main_job "$@"
