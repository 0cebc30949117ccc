# Sourced by the tools/*/run.sh scripts: the one place their pinned Python venvs are made.
#
#   source "$here/../venv.sh"; tool_venv "$here" -r "$here/requirements.txt"
#
# creates $here/.venv (gitignored) on first use, installs the given pip arguments into it and sets
# $venv to its path.

tool_venv() {
    local dir="$1"
    shift
    venv="$dir/.venv"
    local python="${PYTHON:-python3}"
    if [[ ! -x "$venv/bin/python" ]]; then
        echo "$(basename "$dir"): creating $venv" >&2
        "$python" -m venv "$venv"
    fi
    # pip is a no-op when the pins are already satisfied, so this costs little on later runs.
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$@"
}
