# shellcheck shell=bash
# NIR export (docs/nir.md), sourced by scripts/setup.sh: Debian's HDF5 library, which host-trainer
# links for `export --format nir`, and the pinned venv third_party/nir/venv with the `nir` package,
# which `cargo test -p host-trainer --test nir_export` loads the exported graphs with. The snnTorch
# venv of the consumer check (5.4 GB) is not made here: `scripts/nir/make-venv.sh snntorch`.
install_debian libhdf5-dev
if ! python3 -c "import ensurepip" 2>/dev/null; then
    install_debian python3-venv
fi
step "NIR check venv (third_party/nir/venv)"
"$root/scripts/nir/make-venv.sh" nir || fail "could not make the NIR check venv (scripts/nir/make-venv.sh nir)"
