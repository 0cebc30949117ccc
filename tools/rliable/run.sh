#!/usr/bin/env bash
# Regenerates host-trainer's rliable fixtures (host-trainer/tests/fixtures/rliable/*.json).
#
#   tools/rliable/run.sh            record into host-trainer/tests/fixtures/rliable/
#   tools/rliable/run.sh --out DIR  record somewhere else (e.g. to diff against the committed ones)
#
# The venv (tools/rliable/.venv, gitignored) pins the exact versions of requirements.txt.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

source "$here/../venv.sh"
tool_venv "$here" -r "$here/requirements.txt"

exec "$venv/bin/python" "$here/record.py" "$@"
