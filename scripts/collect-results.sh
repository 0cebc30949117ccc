#!/usr/bin/env bash
# Copies the small, re-aggregatable files of every run of a sweep folder into results/: per run
# its resolved config.toml, evals.csv, evals-nominal.csv (runs trained under loop conditions),
# metrics.csv and the sweep markers (sweep.json, done.json);
# never checkpoints, replay buffers or logs of the process. `host-trainer table` and
# `host-trainer plot` read the copies as they read the runs.
#
#   scripts/collect-results.sh sweeps/idp-table1 results/idp-table1
set -euo pipefail
src="${1:?usage: collect-results.sh SWEEP_DIR RESULTS_DIR}"
dst="${2:?usage: collect-results.sh SWEEP_DIR RESULTS_DIR}"
[[ -d "$src" ]] || { echo "collect-results: $src is not a folder" >&2; exit 1; }
n=0
for run in "$src"/*/; do
    [[ -f "$run/config.toml" && -f "$run/evals.csv" ]] || continue
    id="$(basename "$run")"
    mkdir -p "$dst/$id"
    for f in config.toml evals.csv evals-nominal.csv metrics.csv sweep.json done.json; do
        if [[ -f "$run/$f" ]]; then cp "$run/$f" "$dst/$id/$f.tmp" && mv "$dst/$id/$f.tmp" "$dst/$id/$f"; fi
    done
    n=$((n + 1))
done
echo "collect-results: $n runs from $src into $dst"
