#!/usr/bin/env bash
# Retrain the RL opponents exactly (seeded) and ship them into liom_env_node: the five navigating
# pairs of double speaker-listener and the three foraging pairs of LBF, two pairs at a time, with
# the settings of liom_trainer.opponent_training.RECOMMENDED. Logs and per-pair evaluation CSVs go
# to results/opponents/<env>/; the per-pair weights to runs/opponents/<env>/ (a pair already
# trained with the same settings there is not retrained).
set -euo pipefail
# OPPONENT_SET=held_out trains the held-out set instead (new maps, other seeds; no LIOM run meets
# it), into runs/opponents/<env>_held_out/ and results/opponents/<env>_held_out/.
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
set_name=${OPPONENT_SET:-training}
suffix=$([ "$set_name" = held_out ] && echo _held_out || true)
for env in ${ENVS:-double_speaker_listener level_based_foraging}; do
    mkdir -p "results/opponents/$env$suffix" "runs/opponents/$env$suffix"
    start=$(date +%s)
    # The log goes to runs/ while training: a tracked file being written would mark the
    # revision recorded in the weights' provenance as dirty.
    .venv/bin/liom train-opponents --env "$env" --opponent-set "$set_name" --jobs "${JOBS:-2}" --ship 2>&1 |
        tee "runs/opponents/$env$suffix/train.log"
    echo "$env: $(($(date +%s) - start)) s" | tee -a "runs/opponents/$env$suffix/train.log"
    cp runs/opponents/"$env$suffix"/pair*.csv runs/opponents/"$env$suffix"/train.log "results/opponents/$env$suffix/"
done
