#!/usr/bin/env bash
# Usage: bash results/analyses.sh [ANALYSIS ...]   (default: embeddings convergence decoder held-out)
# The paper's analyses (Fig. 3, 4, 5 at the checkpoint, Table 1) of the committed 10M-step
# checkpoints at the default preset, each written to results/analyses/ as a CSV and a PNG per
# environment and method (`liom analyse --help`). An analysis whose files are all there is
# skipped, so a rerun after an interruption does only what is missing; delete a file to redo it.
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

analyses=("$@")
[ ${#analyses[@]} -gt 0 ] || analyses=(embeddings convergence decoder held-out)
for analysis in "${analyses[@]}"; do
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
