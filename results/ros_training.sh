#!/usr/bin/env bash
# Online training over ROS on speaker-listener: `liom launch train` (env, agent and trainer node
# over DDS, one arena of 10 copies) for STEPS steps (default 250000), for each pacing in PACINGS
# (default "exact pipelined": the default pacing, --pipelined) and seeds 0 1 2; then
# `liom launch execute` plays the untrained and the trained agent over ROS, 300 episodes each
# (all ten speakers, seed 1000). Prints one table; the table and the trainers' summary lines go
# to results/ros_training/steps<STEPS>/, the runs and node logs to runs/ros_training/steps<STEPS>/.
# A run already trained there is not trained again.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
steps=${STEPS:-250000}
runs=runs/ros_training/steps$steps
out=results/ros_training/steps$steps
liom=.venv/bin/liom
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
mkdir -p "$runs" "$out"

# The env node's mean return from `liom launch execute` output (its env0 summary line).
return_over_ros() {
    "$liom" launch execute --checkpoint "$1" --episodes 300 --seed 1000 --log-dir "$runs/logs" |
        sed -n 's/^env0: exit 0, //p' | .venv/bin/python -c 'import json, sys; print("{:.2f}".format(json.load(sys.stdin)["return_mean"]))'
}

table=$out/table.md
{
    echo "# bash results/ros_training.sh, revision $(git rev-parse --short HEAD)$(git diff --quiet || echo +dirty), $steps steps per run"
    echo
    echo '| pacing | seed | steps/s | policy lag (mean / max) | untrained return | trained return |'
    echo '|---|---:|---:|---:|---:|---:|'
} >"$table.new"
for pacing in ${PACINGS:-exact pipelined}; do
    for seed in 0 1 2; do
        run=$runs/$pacing-seed$seed
        flags=()
        [ "$pacing" = pipelined ] && flags=(--pipelined)
        if [ ! -f "$run/trainer.json" ]; then
            "$liom" launch train "${flags[@]}" --seed "$seed" --steps "$steps" --run-dir "$run" \
                --log-dir "$runs/logs" | sed -n 's/^trainer: exit 0, //p' >"$run.trainer.json"
            mv "$run.trainer.json" "$run/trainer.json"
        fi
        summary=$(.venv/bin/python -c '
import json, sys
s = json.load(open(sys.argv[1]))
print("{:,.0f} | {:.2f} / {}".format(s["steps"] / s["wall_time_s"], s["policy_lag_mean"], s["policy_lag_max"]))
' "$run/trainer.json")
        untrained=$(return_over_ros "$run/initial_agent.npz")
        trained=$(return_over_ros "$run/agent.npz")
        echo "| $pacing | $seed | $summary | $untrained | $trained |" | tee -a "$table.new"
        cp "$run/trainer.json" "$out/$pacing-seed$seed.trainer.json"
    done
done
mv "$table.new" "$table"
cat "$table"
