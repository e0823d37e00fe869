#!/usr/bin/env bash
# Usage: bash results/ablations.sh GRID   (GRID: results/ablations/<name>.grid)
# Train every variant of a grid file for SEEDS (default 0 1 2) at STEPS (default 1,000,000)
# environment steps, JOBS (default 2) trainings at a time, then print `liom summary` of each
# variant into results/ablations/<name>.md. A grid line is "variant env method [liom train flags]";
# lines starting with # are comments. Resumable: rerun to continue unfinished runs. Runs live in
# runs/ablations/<name>/<variant>/seed<k>/; their evaluation.csv and config.json are copied to
# results/ablations/<name>/<variant>/seed<k>/.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
grid=${1:?usage: ablations.sh results/ablations/NAME.grid}
name=$(basename "$grid" .grid)
export RUNS=$root/runs/ablations/$name
export STEPS=${STEPS:-1000000}
export LIOM=$root/.venv/bin/liom
mkdir -p "$RUNS"
start=$(date +%s)
grep -v '^\s*#' "$grid" | grep -v '^\s*$' | while read -r variant env method flags; do
    for seed in ${SEEDS:-0 1 2}; do echo "$variant $env $method $seed${flags:+ $flags}"; done
done | xargs -P "${JOBS:-2}" -L 1 bash -c '
    variant=$0 env=$1 method=$2 seed=$3; shift 3
    mkdir -p "$RUNS/$variant"
    "$LIOM" train --env "$env" --method "$method" --seed "$seed" --steps "$STEPS" "$@" \
        --run-dir "$RUNS/$variant/seed$seed" --no-progress >"$RUNS/$variant/seed$seed.log" 2>&1
    echo "$variant seed $seed: $(tail -n 1 "$RUNS/$variant/seed$seed.log")"'
echo "grid $name done in $(($(date +%s) - start)) s (this invocation)"
groups=()
for run in "$RUNS"/*/seed*/; do
    copy=$root/results/ablations/$name/${run#"$RUNS"/}
    mkdir -p "$copy"
    cp "$run/evaluation.csv" "$run/config.json" "$copy/"
done
for variant in "$root/results/ablations/$name"/*/; do groups+=("${variant%/}"); done
(cd "$root" && "$LIOM" summary "${groups[@]#"$root"/}") | tee "$root/results/ablations/$name.md"
