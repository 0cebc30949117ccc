#!/usr/bin/env bash
# Regenerates the mujoco-tasks crate's gymnasium conformance fixtures, or prints gymnasium's step rates.
#
#   tools/conformance/run.sh            record into mujoco-tasks/tests/fixtures/
#   tools/conformance/run.sh --timing   print gymnasium env.step() rates per env
#   tools/conformance/run.sh --out DIR  record somewhere else (e.g. to diff against the committed ones)
#   tools/conformance/run.sh --check target/debug/host-trainer
#                                       compare env-replay with fresh gymnasium episodes (other seeds)
#
# The venv (tools/conformance/.venv, gitignored) pins the exact versions the fixtures were made with.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
# imageio and packaging are imported by gymnasium.envs.mujoco (rendering), though nothing here renders.
pins=(mujoco==3.17.0 gymnasium==1.4.0 "numpy>=2,<3" imageio packaging)

source "$here/../venv.sh"
tool_venv "$here" "${pins[@]}"

if [[ $# -eq 0 ]]; then
    set -- --out "$root/mujoco-tasks/tests/fixtures"
fi
exec "$venv/bin/python" "$here/record.py" "$@"
