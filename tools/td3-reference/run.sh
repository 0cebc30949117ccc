#!/usr/bin/env bash
# Trains sfujim/TD3 in JAX on a gymnasium MuJoCo v4 task: the independent TD3 that host-trainer's
# ANN baseline is held against (see README.md).
#
#   tools/td3-reference/run.sh --env Hopper-v4 --seed 0 --out results/td3-reference/Hopper-v4__td3-jax__s0
#
# The venv (tools/td3-reference/.venv, gitignored) pins the versions of requirements.txt. XLA runs on
# one thread unless TD3_REFERENCE_THREADS says otherwise, so that two runs can share two cores.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

source "$here/../venv.sh"
tool_venv "$here" -r "$here/requirements.txt"

if [[ "${TD3_REFERENCE_THREADS:-1}" == 1 ]]; then
    export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
fi
export PYTHONWARNINGS="${PYTHONWARNINGS:-ignore::DeprecationWarning}"
exec "$venv/bin/python" "$here/td3.py" "$@"
