#!/usr/bin/env bash
# Usage: bash results/paper_budget.sh [--snapshot] [ENV ...]   (default: the paper's three
# environments as the paper's authors ran them: the particle tasks with the original MPE physics
# step, speaker_listener_mpe and double_speaker_listener_mpe, and level-based foraging with the
# whole field in view, level_based_foraging_full_sight)
# The paper's budget: LIOM, FIOM and NOM, 5 seeds, STEPS (default 10,000,000) environment steps
# per run, at PRESET (default: default) plus OPTIONS (default: none). Resumable across sessions:
# rerun the same command and every unfinished run continues from its last checkpoint (finished
# ones are skipped, also those published in results/ by another clone), also from a fresh
# checkout: unfinished runs are committed with their checkpoint. JOBS (default 2) trainings at
# a time, one torch thread each; METHODS (default "liom fiom nom") picks which methods this
# invocation trains. After each
# environment, every run's evaluation.csv and config.json are copied to
# results/paper_budget/<env>/<method>/seed<k>/, and the curves and the summary table are drawn
# from them (results/paper_budget/<env>.{csv,png,md}: the table at the last evaluation, and
# again with each seed's return the mean of its last 40 evaluations), including runs still
# unfinished.
# --snapshot does only that copying and drawing, for runs still training (to commit them).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export STEPS=${STEPS:-10000000}
export PRESET=${PRESET:-default}
export OPTIONS=${OPTIONS:-}
methods=${METHODS:-liom fiom nom}
export LIOM=$root/.venv/bin/liom
out=$root/results/paper_budget
export out  # read by each run's shell below
# shellcheck source=results/grid_runs.sh
. "$root/results/grid_runs.sh"
snapshot=false
if [ "${1:-}" = --snapshot ]; then
    snapshot=true
    shift
fi

# Copy every run of ENV (evaluation, config; the checkpoint of an unfinished one) into
# results/, and draw its curves and summary table.
publish() {
    local env=$1
    publish_runs "$RUNS" "$out/$env"
    "$LIOM" curves --runs "$out/$env" --out "$out/$env" \
        --title "${env//_/-}, preset $PRESET, budget 5 seeds x $("$root/.venv/bin/python" -c "from liom_trainer.curves import format_steps; print(format_steps($STEPS))") steps"
    local groups=() method
    for method in liom fiom nom; do
        [ -d "$out/$env/$method" ] && groups+=("results/paper_budget/$env/$method")
    done
    # One evaluation is 100 episodes; the mean of the last 40 (1M steps on the particle tasks)
    # gives each seed's level with a tenth of the noise.
    (cd "$root" && "$LIOM" summary --per-seed "${groups[@]}" && echo &&
        "$LIOM" summary --window 40 "${groups[@]}") | tee "$out/$env.md"
}

for env in ${@:-speaker_listener_mpe double_speaker_listener_mpe level_based_foraging_full_sight}; do
    export ENV=$env RUNS=$root/runs/paper_budget/$env
    mkdir -p "$RUNS" "$out"
    if $snapshot; then
        publish "$env"
        continue
    fi
    # A run this clone has not trained yet continues from its committed checkpoint, if any
    # (unfinished runs are committed with theirs, so a fresh checkout resumes the grid).
    restore_runs "$out/$env" "$RUNS"
    start=$(date +%s)
    for seed in 0 1 2 3 4; do for method in $methods; do echo "$method $seed"; done; done |
        xargs -P "${JOBS:-2}" -L 1 bash -c '
            # A run finished and published by another clone is not trained again here.
            if finished_elsewhere "$RUNS/$0/seed$1" "$out/$ENV/$0/seed$1"; then
                echo "$ENV $0 seed $1: finished (published)"
                exit 0
            fi
            # shellcheck disable=SC2086 # OPTIONS is a list of flags
            "$LIOM" train --env "$ENV" --preset "$PRESET" --method "$0" --seed "$1" --steps "$STEPS" \
                $OPTIONS --run-dir "$RUNS/$0/seed$1" --no-progress >>"$RUNS/$0-seed$1.log" 2>&1
            echo "$ENV $0 seed $1: $(tail -n 1 "$RUNS/$0-seed$1.log")"'
    echo "$env: runs done in $(($(date +%s) - start)) s (this invocation)"
    publish "$env"
done
