# shellcheck shell=bash
# C API (snn-core-c/README.md), sourced by scripts/setup.sh: Debian's Cortex-M cross compiler and
# newlib, which `cargo test -p snn-core-c --test golden_c` builds the C golden program with before
# running it on QEMU's mps2-an386.
install_debian gcc-arm-none-eabi libnewlib-arm-none-eabi
