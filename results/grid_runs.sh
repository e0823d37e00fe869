# Sourced by results/ablations.sh and results/paper_budget.sh: how a grid's runs move between this
# clone's runs/ (where they train) and results/ (what is committed), so that any clone resumes
# the grid. A run is a directory with evaluation.csv, config.json and, while it trains,
# checkpoint.npz; its budget is the total_steps of its own config.json.

# The step of a run's last evaluation (the first column of the last row of its evaluation.csv).
last_step() { tail -n 1 "$1/evaluation.csv" | cut -d, -f1; }

# The run's own budget, from its config.json.
budget() { sed -n 's/.*"total_steps": \([0-9]*\).*/\1/p' "$1/config.json"; }

# Copy every run under RUNS to the same place under PUBLISHED: its evaluation and configuration,
# and the checkpoint of a run short of its budget, which a fresh checkout continues from.
publish_runs() {
    local runs=$1 published=$2 run copy
    for run in "$runs"/*/seed*/; do
        run=${run%/}
        [ -e "$run/evaluation.csv" ] || continue
        copy=$published/${run#"$runs"/}
        mkdir -p "$copy"
        cp "$run/evaluation.csv" "$run/config.json" "$copy/"
        if [ "$(last_step "$run")" -lt "$(budget "$run")" ] && [ -e "$run/checkpoint.npz" ]; then
            cp "$run/checkpoint.npz" "$copy/"
        else
            rm -f "$copy/checkpoint.npz"
        fi
    done
}

# Copy the checkpoint of every run under RUNS that reached its budget to the same place under
# KEPT (only the checkpoint: its evaluation and configuration are published beside the grid).
keep_checkpoints() {
    local runs=$1 kept=$2 run copy
    for run in "$runs"/*/seed*/; do
        run=${run%/}
        [ -e "$run/checkpoint.npz" ] && [ -e "$run/evaluation.csv" ] || continue
        [ "$(last_step "$run")" -ge "$(budget "$run")" ] || continue
        copy=$kept/${run#"$runs"/}
        mkdir -p "$copy"
        cp "$run/checkpoint.npz" "$copy/"
    done
}

# A run under PUBLISHED with a checkpoint that this clone has not trained yet continues from it:
# the three files go to the same place under RUNS.
restore_runs() {
    local published=$1 runs=$2 saved from run
    for saved in "$published"/*/seed*/checkpoint.npz; do
        [ -e "$saved" ] || continue
        from=$(dirname "$saved")
        run=$runs/${from#"$published"/}
        if [ ! -e "$run/checkpoint.npz" ]; then
            mkdir -p "$run"
            cp "$from/checkpoint.npz" "$from/evaluation.csv" "$from/config.json" "$run/"
        fi
    done
}

# Succeeds when RUN has nothing to continue from here and its PUBLISHED copy reached its budget:
# a run another clone finished, which is not trained again.
finished_elsewhere() {
    local run=$1 published=$2
    [ ! -e "$run/checkpoint.npz" ] && [ -e "$published/evaluation.csv" ] && [ -e "$published/config.json" ] &&
        [ "$(last_step "$published")" -ge "$(budget "$published")" ]
}

# The runs' own shells (xargs bash -c) call these too.
export -f last_step budget finished_elsewhere
