#!/usr/bin/env bash
# Reproduce results/speaker_listener.{csv,png}; see compare_methods.sh (STEPS, OPTIONS, JOBS, RUNS).
exec bash "$(dirname "${BASH_SOURCE[0]}")/compare_methods.sh" speaker_listener
