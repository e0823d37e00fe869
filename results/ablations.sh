#!/usr/bin/env bash
# Usage: bash results/ablations.sh [--snapshot] GRID   (GRID: results/ablations/<name>.grid)
# Train every variant of a grid file for SEEDS (default 0 1 2) at STEPS (default 1,000,000)
# environment steps, JOBS (default 2) trainings at a time, then print `liom summary` of each
# variant into results/ablations/<name>.md. A grid line is "variant env method [liom train flags]";
# lines starting with # are comments. Resumable: rerun to continue unfinished runs. Runs live in
# runs/ablations/<name>/<variant>/seed<k>/; their evaluation.csv and config.json are copied to
# results/ablations/<name>/<variant>/seed<k>/, with the checkpoint of a run short of its budget,
# so that a fresh checkout continues it. --snapshot does only that copying and the summary, for
# committing a grid whose runs are still training. With WINDOW=N the summary is given again with
# each seed's return the mean of its last N evaluations (up to the step all seeds reached).
# With KEEP_CHECKPOINTS=1 the checkpoint of every finished run is also copied to
# results/ablations/<name>_checkpoints/<variant>/seed<k>/, for the analyses that play it.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=results/grid_runs.sh
. "$root/results/grid_runs.sh"
snapshot=false
if [ "${1:-}" = --snapshot ]; then
    snapshot=true
    shift
fi
grid=${1:?usage: ablations.sh [--snapshot] results/ablations/NAME.grid}
name=$(basename "$grid" .grid)
export RUNS=$root/runs/ablations/$name
export STEPS=${STEPS:-1000000}
export LIOM=$root/.venv/bin/liom
out=$root/results/ablations/$name
mkdir -p "$RUNS"

publish() {
    local groups=() variant
    publish_runs "$RUNS" "$out"
    if [ "${KEEP_CHECKPOINTS:-0}" = 1 ]; then keep_checkpoints "$RUNS" "${out}_checkpoints"; fi
    for variant in "$out"/*/; do groups+=("${variant%/}"); done
    (
        cd "$root"
        "$LIOM" summary "${groups[@]#"$root"/}"
        if [ -n "${WINDOW:-}" ]; then
            echo
            "$LIOM" summary --window "$WINDOW" "${groups[@]#"$root"/}"
        fi
    ) | tee "$root/results/ablations/$name.md"
}

if $snapshot; then
    publish
    exit 0
fi
# A run this clone has not trained yet continues from its committed checkpoint, if any.
restore_runs "$out" "$RUNS"
export out
start=$(date +%s)
grep -v '^\s*#' "$grid" | grep -v '^\s*$' | while read -r variant env method flags; do
    for seed in ${SEEDS:-0 1 2}; do echo "$variant $env $method $seed${flags:+ $flags}"; done
done | xargs -P "${JOBS:-2}" -L 1 bash -c '
    variant=$0 env=$1 method=$2 seed=$3; shift 3
    mkdir -p "$RUNS/$variant"
    if finished_elsewhere "$RUNS/$variant/seed$seed" "$out/$variant/seed$seed"; then
        echo "$variant seed $seed: published without a checkpoint (finished), not trained again"
        exit 0
    fi
    "$LIOM" train --env "$env" --method "$method" --seed "$seed" --steps "$STEPS" "$@" \
        --run-dir "$RUNS/$variant/seed$seed" --no-progress >>"$RUNS/$variant/seed$seed.log" 2>&1
    echo "$variant seed $seed: $(tail -n 1 "$RUNS/$variant/seed$seed.log")"'
echo "grid $name done in $(($(date +%s) - start)) s (this invocation)"
publish
