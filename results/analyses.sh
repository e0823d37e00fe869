#!/usr/bin/env bash
# Usage: bash results/analyses.sh [ANALYSIS ...]
#   (default: embeddings convergence decoder held-out decoder-curve encoder-inputs opponent-count report)
# The paper's analyses (Fig. 3, 4, 5 at the checkpoint, Table 1) of the committed 10M-step
# checkpoints at the default preset, each written to results/analyses/ as a CSV and a PNG per
# environment and method (`liom analyse --help`). An analysis whose files are all there is
# skipped, so a rerun after an interruption does only what is missing; delete a file to redo it.
# The grids' figures are drawn again on every run from the committed grid results, as far as
# they have come: decoder-curve (Fig. 5 over training, `liom curves`), encoder-inputs (Fig. 6) and
# opponent-count (Fig. 7, both `liom summary --out`, each seed the mean of its last 40
# evaluations). report writes the table of results/paper.md from all of them (`liom report`).
# Which checkpoints: the default preset's, 5 seeds where they survive (see each folder's README):
#   speaker_listener_mpe        LIOM: ablations/input_scale_10m_checkpoints (seeds 0-4)
#                               FIOM: paper_budget_checkpoints (seeds 3, 4)
#   double_speaker_listener_mpe LIOM: ablations/dsl_replay_1_scale_3_10m_checkpoints (0-4)
#                               FIOM: ablations/dsl_fiom_replay_1_scale_3_10m_checkpoints (0-4)
#   level_based_foraging_full_sight  LIOM and FIOM: paper_budget_checkpoints (seeds 1-4)
#   NOM (held-out only): paper_budget_checkpoints (particle tasks seeds 3, 4; foraging 1-4) and,
#       for the particle tasks' seeds 0-2, ablations/nom_checkpoints_again_checkpoints
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export OPENBLAS_NUM_THREADS=1
liom=$root/.venv/bin/liom
out=$root/results/analyses
mkdir -p "$out"
r=$root/results
declare -A liom_runs fiom_runs nom_runs
liom_runs[speaker_listener_mpe]=$(echo "$r"/ablations/input_scale_10m_checkpoints/liom_sl_mpe/seed*)
fiom_runs[speaker_listener_mpe]=$(echo "$r"/paper_budget_checkpoints/speaker_listener_mpe/fiom/seed*)
liom_runs[double_speaker_listener_mpe]=$(echo "$r"/ablations/dsl_replay_1_scale_3_10m_checkpoints/liom_replay_1_scale_3/seed*)
fiom_runs[double_speaker_listener_mpe]=$(echo "$r"/ablations/dsl_fiom_replay_1_scale_3_10m_checkpoints/fiom_replay_1_scale_3/seed*)
liom_runs[level_based_foraging_full_sight]=$(echo "$r"/paper_budget_checkpoints/level_based_foraging_full_sight/liom/seed*)
fiom_runs[level_based_foraging_full_sight]=$(echo "$r"/paper_budget_checkpoints/level_based_foraging_full_sight/fiom/seed*)
for env in speaker_listener_mpe double_speaker_listener_mpe level_based_foraging_full_sight; do
    nom_runs[$env]=$(echo "$r"/paper_budget_checkpoints/$env/nom/seed*)
done
# The particle tasks' NOM seeds 0-2, trained again (nom_checkpoints_again.grid).
nom_runs[speaker_listener_mpe]+=" $(echo "$r"/ablations/nom_checkpoints_again_checkpoints/nom_sl/seed*)"
nom_runs[double_speaker_listener_mpe]+=" $(echo "$r"/ablations/nom_checkpoints_again_checkpoints/nom_dsl/seed*)"
revision=$(git -C "$root" rev-parse --short HEAD)

# Full LIOM (and, for Fig. 7's k = 10, each method on all ten opponents) at the default preset.
declare -A full_liom=(
    [sl]=$r/ablations/input_scale_10m/liom_sl_mpe
    [dsl]=$r/ablations/dsl_replay_1_scale_3_10m/liom_replay_1_scale_3
    [lbf]=$r/ablations/input_scale_10m/liom_lbf_full_sight
)
all_opponents="${full_liom[dsl]} $r/ablations/dsl_fiom_replay_1_scale_3_10m/fiom_replay_1_scale_3 $r/paper_budget/double_speaker_listener_mpe/nom"

declare -A task=([sl]=speaker_listener_mpe [dsl]=double_speaker_listener_mpe [lbf]=level_based_foraging_full_sight)

# Every seed*/ group under a grid's results, or nothing when the grid has no runs yet.
grid_groups() {
    local g
    for g in "$r/ablations/$1"/*/; do
        if [ -d "$g" ]; then echo "${g%/}"; fi
    done
}

# Run a drawing command quietly into the log of its figure, the revision first.
drawn() {
    local log=$out/$1.log; shift
    { echo "# bash results/analyses.sh at $revision"; "$@"; } 2>&1 | sed "s|$root/||g" > "$log"
    tail -n +2 "$log"
}

grid_figure() {
    local analysis=$1 g groups m run methods
    case $analysis in
        decoder-curve)
            for g in sl dsl lbf; do
                # Each method as far as it has come; one not started yet is left out of the figure.
                methods=()
                for m in liom fiom; do
                    run=results/ablations/${g}_decoder_curve/${m}_$g
                    if [ -d "$root/$run" ]; then methods+=("$m=$run"); fi
                done
                [ ${#methods[@]} -gt 0 ] || { echo "analyses: ${g}_decoder_curve has no runs yet; skipped"; continue; }
                (cd "$root" && drawn "${g}_decoder_curve" "$liom" curves --column eval_decoder_accuracy \
                    --method "${methods[@]}" --out "results/analyses/${g}_decoder_curve" \
                    --title "${task[$g]}: the decoder's action accuracy at step 20 (Fig. 5)")
            done ;;
        encoder-inputs)
            for g in sl dsl lbf; do
                groups=$(grid_groups "${g}_encoder_inputs")
                [ -n "$groups" ] || { echo "analyses: ${g}_encoder_inputs has no runs yet; skipped"; continue; }
                # shellcheck disable=SC2086  # the group lists are word lists
                (cd "$root" && drawn "${g}_encoder_inputs" "$liom" summary --window 40 --finished \
                    --out "results/analyses/${g}_encoder_inputs" --title "${task[$g]}: LIOM's encoder inputs (Fig. 6)" \
                    "${full_liom[$g]#"$root"/}" $(for x in $groups; do echo "${x#"$root"/}"; done))
            done ;;
        opponent-count)
            groups=$(grid_groups dsl_opponent_count)
            if [ -z "$groups" ]; then
                echo "analyses: dsl_opponent_count has no runs yet; skipped"
                return
            fi
            # shellcheck disable=SC2086
            (cd "$root" && drawn dsl_opponent_count "$liom" summary --window 40 --finished \
                --out results/analyses/dsl_opponent_count --title "double_speaker_listener_mpe: the number of training opponents (Fig. 7)" \
                $(for x in $groups $all_opponents; do echo "${x#"$root"/}"; done)) ;;
        report)
            (cd "$root" && "$liom" report) ;;
    esac
}

analyses=("$@")
[ ${#analyses[@]} -gt 0 ] ||
    analyses=(embeddings convergence decoder held-out decoder-curve encoder-inputs opponent-count report)
for analysis in "${analyses[@]}"; do
    case $analysis in
        decoder-curve | encoder-inputs | opponent-count | report) grid_figure "$analysis"; continue ;;
    esac
    for env in speaker_listener_mpe double_speaker_listener_mpe level_based_foraging_full_sight; do
        case $analysis in
            decoder) files="$out/${env}_decoder.csv $out/${env}_decoder.png"
                     runs="${liom_runs[$env]} ${fiom_runs[$env]}" ;;
            held-out) files="$out/${env}_held_out.csv $out/${env}_held_out.png"
                      runs="${liom_runs[$env]} ${fiom_runs[$env]} ${nom_runs[$env]}" ;;
            *) files="$out/${env}_liom_$analysis.csv $out/${env}_liom_$analysis.png"
               runs=${liom_runs[$env]} ;;
        esac
        done_already=true
        for f in $files; do [ -e "$f" ] || done_already=false; done
        if $done_already; then
            echo "analyses: $analysis on $env is there; skipped"
            continue
        fi
        # shellcheck disable=SC2086  # the run lists are word lists
        "$liom" analyse "$analysis" $runs --out "$out" | tee "$out/${env}_$analysis.log.tmp"
        { echo "# bash results/analyses.sh $analysis at $revision"; cat "$out/${env}_$analysis.log.tmp"; } \
            | sed "s|$root/||g" > "$out/${env}_$analysis.log"
        rm "$out/${env}_$analysis.log.tmp"
    done
done
