#!/usr/bin/env bash
# Reproduce results/speaker_listener.{csv,png}: LIOM, FIOM and NOM on speaker-listener, 5 seeds,
# STEPS environment steps per run, the paper's hyperparameters plus OPTIONS (default: the three
# changes that make training stable here, see src/liom_trainer/README.md; OPTIONS= for none).
# Resumable: rerunning continues every unfinished run from its last checkpoint. Two trainings run
# at a time by default (JOBS=2; one torch thread each, for a 2-core machine). Each run's evaluation.csv and
# config.json are copied to results/speaker_listener/ so the curves can be redrawn from the repo.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export STEPS=${STEPS:-5000000}
export OPTIONS=${OPTIONS---reward-scale 0.1 --bootstrap-truncated --mmd-weight 3}
export RUNS=${RUNS:-$root/runs/speaker_listener}
export LIOM=$root/.venv/bin/liom
jobs=${JOBS:-2}
mkdir -p "$RUNS"
start=$(date +%s)
for seed in 0 1 2 3 4; do for method in liom fiom nom; do echo "$method $seed"; done; done |
    xargs -P "$jobs" -L 1 bash -c '
        # shellcheck disable=SC2086 # OPTIONS is a list of flags
        "$LIOM" train --env speaker_listener --method "$0" --seed "$1" --steps "$STEPS" $OPTIONS \
            --run-dir "$RUNS/$0/seed$1" --no-progress >"$RUNS/$0-seed$1.log" 2>&1
        tail -n 1 "$RUNS/$0-seed$1.log"'
echo "all runs done in $(($(date +%s) - start)) s (this invocation)"
for run in "$RUNS"/*/seed*; do
    copy=$root/results/speaker_listener/${run#"$RUNS"/}
    mkdir -p "$copy"
    cp "$run/evaluation.csv" "$run/config.json" "$copy/"
done
"$LIOM" curves --runs "$root/results/speaker_listener" --method liom fiom nom \
    --out "$root/results/speaker_listener" --title "speaker-listener, 5 seeds, $STEPS steps"
