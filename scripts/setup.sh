#!/usr/bin/env bash
# One idempotent set-up step for a fresh machine: libmujoco 3.17.0 from the PyPI wheel, the rustup
# cross targets, and Debian's qemu-system-arm. Every step checks before it acts, so a second run is quick.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
mj_dir="$root/third_party/mujoco"
mj_lib="$mj_dir/lib"
wheel_name="mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl"
wheel_sha256="d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874"
lib_sha256="23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad"
targets=(thumbv7em-none-eabihf thumbv6m-none-eabi riscv32imc-unknown-none-elf)

fail() { echo "setup: FAILED: $*" >&2; exit 1; }
step() { echo "setup: $*"; }

sha_of() { sha256sum "$1" | cut -d' ' -f1; }

install_mujoco() {
    if [[ -f "$mj_lib/libmujoco.so.3.17.0" && "$(sha_of "$mj_lib/libmujoco.so.3.17.0")" == "$lib_sha256" && -L "$mj_lib/libmujoco.so" ]]; then
        step "libmujoco 3.17.0 already in third_party/mujoco/lib"
        return
    fi
    command -v python3 >/dev/null || fail "python3 is needed to fetch the mujoco wheel from PyPI"
    mkdir -p "$mj_dir/wheel" "$mj_lib"
    local wheel="$mj_dir/wheel/$wheel_name"
    if [[ ! -f "$wheel" || "$(sha_of "$wheel")" != "$wheel_sha256" ]]; then
        step "downloading mujoco==3.17.0 wheel from PyPI"
        rm -f "$wheel"
        python3 -m pip download --quiet --no-deps --only-binary=:all: --platform manylinux_2_28_x86_64 \
            --python-version 3.11 --implementation cp --abi cp311 -d "$mj_dir/wheel" mujoco==3.17.0 \
            || fail "pip could not download mujoco==3.17.0 from PyPI (is the PyPI registry reachable?)"
        [[ -f "$wheel" ]] || fail "pip did not produce $wheel_name"
    fi
    [[ "$(sha_of "$wheel")" == "$wheel_sha256" ]] || fail "sha256 of $wheel_name is $(sha_of "$wheel"), expected $wheel_sha256"
    step "extracting libmujoco.so.3.17.0"
    python3 - "$wheel" "$mj_lib" <<'PY' || fail "could not extract libmujoco.so.3.17.0 from the wheel"
import sys, zipfile, os
wheel, out = sys.argv[1], sys.argv[2]
data = zipfile.ZipFile(wheel).read("mujoco/libmujoco.so.3.17.0")
tmp = os.path.join(out, "libmujoco.so.3.17.0.tmp")
with open(tmp, "wb") as f:
    f.write(data)
os.chmod(tmp, 0o755)
os.replace(tmp, os.path.join(out, "libmujoco.so.3.17.0"))
PY
    [[ "$(sha_of "$mj_lib/libmujoco.so.3.17.0")" == "$lib_sha256" ]] || fail "sha256 of the extracted libmujoco.so.3.17.0 does not match"
    ln -sfn libmujoco.so.3.17.0 "$mj_lib/libmujoco.so"
    rm -rf "$mj_dir/wheel"
}

install_targets() {
    local installed missing=()
    installed="$(rustup target list --installed)" || fail "rustup is not available"
    for t in "${targets[@]}"; do grep -qx "$t" <<<"$installed" || missing+=("$t"); done
    if ((${#missing[@]})); then
        step "rustup target add ${missing[*]}"
        rustup target add "${missing[@]}" || fail "rustup could not add targets: ${missing[*]}"
    else
        step "rustup targets present"
    fi
}

install_qemu() {
    if command -v qemu-system-arm >/dev/null; then
        step "qemu-system-arm present"
        return
    fi
    command -v apt-get >/dev/null || fail "qemu-system-arm is missing and apt-get is not available to install it"
    local sudo=""
    [[ $(id -u) -eq 0 ]] || sudo="sudo"
    step "installing qemu-system-arm from Debian"
    $sudo apt-get update -qq || fail "apt-get update failed (is the Debian registry reachable?)"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq qemu-system-arm >/dev/null \
        || fail "apt-get install qemu-system-arm failed"
}

build_firmware() {
    local elf="$root/firmware/target/thumbv7em-none-eabihf/release/hil-firmware"
    local dsp_elf="$root/firmware/target/dsp/thumbv7em-none-eabihf/release/hil-firmware"
    local embedded_elf="$root/firmware/target/thumbv7em-none-eabihf/embedded/hil-firmware"
    local board_elf="$root/firmware/boards/nucleo-f411re/target/thumbv7em-none-eabihf/embedded/nucleo-f411re"
    command -v cargo >/dev/null || fail "cargo is needed to build the firmware"
    # cargo rebuilds only what changed; SNN_MODEL is cleared so the ELF embeds the golden lif_i16 the tests expect.
    step "building the firmware (firmware/, release, embedded model snn-core/tests/golden/lif_i16.snn)"
    (cd "$root/firmware" && env -u SNN_MODEL cargo build --release --quiet) \
        || fail "the firmware did not build (cd firmware && cargo build --release)"
    [[ -f "$elf" ]] || fail "the firmware build produced no $elf"
    # The dsp build has its own target directory, so neither build invalidates the other.
    step "building the dsp firmware (--features dsp, firmware/target/dsp, for firmware-sim bench)"
    (cd "$root/firmware" && env -u SNN_MODEL cargo build --release --quiet --features dsp --target-dir target/dsp) \
        || fail "the dsp firmware did not build (cd firmware && cargo build --release --features dsp --target-dir target/dsp)"
    [[ -f "$dsp_elf" ]] || fail "the dsp firmware build produced no $dsp_elf"
    # The deployed-controller footprint: its own profile directory, so again nothing is invalidated.
    step "building the embedded-only firmware (--profile embedded --features embedded-only,dsp, model firmware/models/hopper-i8.snn)"
    (cd "$root/firmware" && SNN_MODEL=models/hopper-i8.snn cargo build --profile embedded --quiet --features embedded-only,dsp) \
        || fail "the embedded-only firmware did not build (cd firmware && SNN_MODEL=models/hopper-i8.snn cargo build --profile embedded --features embedded-only,dsp)"
    [[ -f "$embedded_elf" ]] || fail "the embedded-only firmware build produced no $embedded_elf"
    # The same controller on a real board: its own cargo project and target directory.
    step "building the Nucleo-F411RE firmware (firmware/boards/nucleo-f411re, --profile embedded, model firmware/models/hopper-i8.snn)"
    (cd "$root/firmware/boards/nucleo-f411re" && SNN_MODEL=models/hopper-i8.snn cargo build --profile embedded --quiet) \
        || fail "the Nucleo-F411RE firmware did not build (cd firmware/boards/nucleo-f411re && SNN_MODEL=models/hopper-i8.snn cargo build --profile embedded)"
    [[ -f "$board_elf" ]] || fail "the Nucleo-F411RE firmware build produced no $board_elf"
}

# Debian packages the steps in scripts/setup.d/ need, one apt-get for all that are missing.
install_debian() {
    local missing=()
    for p in "$@"; do dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p"); done
    ((${#missing[@]})) || return 0
    command -v apt-get >/dev/null || fail "Debian packages ${missing[*]} are missing and apt-get is not available"
    local sudo=""
    [[ $(id -u) -eq 0 ]] || sudo="sudo"
    step "installing ${missing[*]} from Debian"
    $sudo apt-get update -qq || fail "apt-get update failed (is the Debian registry reachable?)"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null \
        || fail "apt-get install ${missing[*]} failed"
}

install_mujoco
install_targets
install_qemu
build_firmware
# One file a component (C API, NIR export, ...), each idempotent like the steps above.
for extra in "$root"/scripts/setup.d/*.sh; do
    [[ -e "$extra" ]] || continue
    # shellcheck source=/dev/null
    source "$extra"
done
step "done"
