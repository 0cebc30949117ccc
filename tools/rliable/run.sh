#!/usr/bin/env bash
# Regenerates host-trainer's rliable fixtures (host-trainer/tests/fixtures/rliable/*.json).
#
#   tools/rliable/run.sh            record into host-trainer/tests/fixtures/rliable/
#   tools/rliable/run.sh --out DIR  record somewhere else (e.g. to diff against the committed ones)
#
# The venv (tools/rliable/.venv, gitignored) pins the exact versions of requirements.txt.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"

python="${PYTHON:-python3}"
if [[ ! -x "$venv/bin/python" ]]; then
    echo "rliable: creating $venv" >&2
    "$python" -m venv "$venv"
fi
# pip is a no-op when the pins are already satisfied, so this costs little on later runs.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements.txt"

exec "$venv/bin/python" "$here/record.py" "$@"
