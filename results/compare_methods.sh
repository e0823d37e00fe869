#!/usr/bin/env bash
# Usage: bash results/compare_methods.sh ENV
# Reproduce the earlier results/ENV.{csv,png}: LIOM, FIOM and NOM on ENV, 5 seeds, STEPS environment
# steps per run, the paper preset plus OPTIONS (per-environment defaults below: the changes that
# made training stable then; OPTIONS= for none), on the Euclidean-reward particle tasks those
# results used (speaker_listener_euclidean, double_speaker_listener_euclidean). The paper-budget
# runs at the current presets are results/paper_budget.sh.
# Resumable: rerunning continues every unfinished run from its last checkpoint. Two trainings run
# at a time by default (JOBS=2; one torch thread each, for a 2-core machine). Each run's
# evaluation.csv and config.json are copied to results/ENV/ so the curves can be redrawn from the repo.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export ENV=${1:?usage: compare_methods.sh speaker_listener|double_speaker_listener|level_based_foraging}
case $ENV in
    speaker_listener) steps=5000000 options='--reward-scale 0.1 --bootstrap-truncated --mmd-weight 3' ;;
    double_speaker_listener) steps=3000000 options='--reward-scale 0.1 --bootstrap-truncated --mmd-weight 3' ;;
    # LBF's rewards are sparse shares of at most 1 per episode: not scaled down.
    level_based_foraging) steps=2000000 options='--bootstrap-truncated --mmd-weight 3' ;;
    *) echo "compare_methods.sh: unknown environment $ENV" >&2; exit 2 ;;
esac
task=$ENV
case $ENV in *speaker_listener) task=${ENV}_euclidean ;; esac
export TASK=$task
export STEPS=${STEPS:-$steps}
export OPTIONS=${OPTIONS-$options}
export RUNS=${RUNS:-$root/runs/$ENV}
export LIOM=$root/.venv/bin/liom
jobs=${JOBS:-2}
mkdir -p "$RUNS"
start=$(date +%s)
for seed in 0 1 2 3 4; do for method in liom fiom nom; do echo "$method $seed"; done; done |
    xargs -P "$jobs" -L 1 bash -c '
        # shellcheck disable=SC2086 # OPTIONS is a list of flags
        "$LIOM" train --env "$TASK" --preset paper --method "$0" --seed "$1" --steps "$STEPS" $OPTIONS \
            --run-dir "$RUNS/$0/seed$1" --no-progress >"$RUNS/$0-seed$1.log" 2>&1
        tail -n 1 "$RUNS/$0-seed$1.log"'
echo "all runs done in $(($(date +%s) - start)) s (this invocation)"
for run in "$RUNS"/*/seed*; do
    copy=$root/results/$ENV/${run#"$RUNS"/}
    mkdir -p "$copy"
    cp "$run/evaluation.csv" "$run/config.json" "$copy/"
done
"$LIOM" curves --runs "$root/results/$ENV" --method liom fiom nom \
    --out "$root/results/$ENV" --title "${ENV//_/-}, 5 seeds, $("$root/.venv/bin/python" -c "from liom_trainer.curves import format_steps; print(format_steps($STEPS))") steps"
