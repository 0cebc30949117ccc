#!/usr/bin/env bash
# Copies the small, re-aggregatable files of every run of a sweep folder into results/: per run
# its resolved config.toml, evals.csv, evals-nominal.csv (runs trained under loop conditions),
# metrics.csv and the sweep markers (sweep.json, done.json);
# never checkpoints, replay buffers or logs of the process. `host-trainer table` and
# `host-trainer plot` read the copies as they read the runs.
#
# --finished takes only the runs with done.json, for a sweep that later sessions complete (a
# partial run would be restarted there and its committed copy replaced).
#
#   scripts/collect-results.sh sweeps/idp-table1 results/idp-table1
#   scripts/collect-results.sh --finished sweeps/hopper-walker results/hopper-walker
set -euo pipefail
finished=0
if [[ "${1:-}" == --finished ]]; then finished=1; shift; fi
usage="usage: collect-results.sh [--finished] SWEEP_DIR RESULTS_DIR"
src="${1:?$usage}"
dst="${2:?$usage}"
[[ -d "$src" ]] || { echo "collect-results: $src is not a folder" >&2; exit 1; }
n=0
for run in "$src"/*/; do
    [[ -f "$run/config.toml" && -f "$run/evals.csv" ]] || continue
    [[ $finished == 0 || -f "$run/done.json" ]] || continue
    id="$(basename "$run")"
    mkdir -p "$dst/$id"
    for f in config.toml evals.csv evals-nominal.csv metrics.csv sweep.json done.json; do
        if [[ -f "$run/$f" ]]; then cp "$run/$f" "$dst/$id/$f.tmp" && mv "$dst/$id/$f.tmp" "$dst/$id/$f"; fi
    done
    n=$((n + 1))
done
echo "collect-results: $n runs from $src into $dst"
