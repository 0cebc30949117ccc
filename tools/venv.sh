# Sourced by the tools/*/run.sh scripts: the one place their pinned Python venvs are made.
#
#   source "$here/../venv.sh"; tool_venv NAME "$here" -r "$here/requirements.txt"
#
# creates $here/.venv (gitignored) on first use, installs the given pip arguments into it and sets
# $venv to its path.

tool_venv() {
    local name="$1" dir="$2"
    shift 2
    venv="$dir/.venv"
    local python="${PYTHON:-python3}"
    if [[ ! -x "$venv/bin/python" ]]; then
        echo "$name: creating $venv" >&2
        "$python" -m venv "$venv"
    fi
    # pip is a no-op when the pins are already satisfied, so this costs little on later runs.
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@"
}
