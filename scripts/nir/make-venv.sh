#!/usr/bin/env bash
# Creates or refreshes a pinned venv for the NIR checks (docs/nir.md); a no-op when it matches its
# requirements file.
#
#   scripts/nir/make-venv.sh nir        third_party/nir/venv: nir, h5py, numpy (the default tests;
#                                       scripts/setup.sh runs this)
#   scripts/nir/make-venv.sh snntorch   third_party/nir/snntorch-venv: snnTorch and torch, about
#                                       5.4 GB, for `cargo test -p host-trainer --test nir_export -- --ignored`
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
case "${1:-}" in
    nir) venv="$root/third_party/nir/venv" req="$here/requirements.txt" probe="import nir, h5py, numpy" ;;
    snntorch) venv="$root/third_party/nir/snntorch-venv" req="$here/requirements-snntorch.txt" probe="import snntorch, nirtorch, nir, torch" ;;
    *) echo "usage: $0 nir|snntorch" >&2; exit 2 ;;
esac

# The stamp records which requirements the venv was built from, so an edited pin rebuilds it.
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [[ -x "$venv/bin/python" && -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
    echo "nir: $venv matches $(basename "$req")"
    exit 0
fi
python="${PYTHON:-python3}"
if [[ ! -x "$venv/bin/python" ]]; then
    echo "nir: creating $venv"
    "$python" -m venv "$venv" || { echo "nir: $python -m venv failed (Debian: apt-get install python3-venv)" >&2; exit 1; }
fi
echo "nir: installing $(basename "$req") into $venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" \
    || { echo "nir: pip could not install $req (is PyPI reachable?)" >&2; exit 1; }
"$venv/bin/python" -c "$probe" || { echo "nir: the venv does not import: $probe" >&2; exit 1; }
echo "$want" > "$stamp"
