#!/usr/bin/env bash
# Set up a fresh machine for Hexamac: Debian's AVR toolchain and simulator
# (for the flash-equivalence tests), this package with its test and accel
# extras, and the mypyc build of the hot modules (docs/accel.md).
# Safe to run again: it installs only what is missing and rebuilds only what
# changed.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v avr-gcc >/dev/null 2>&1 || need_apt+=(gcc-avr)
[ -e /usr/lib/avr/include/avr/io.h ] || need_apt+=(avr-libc)
command -v simavr >/dev/null 2>&1 || need_apt+=(simavr)
[ -e /usr/include/simavr/sim_avr.h ] || need_apt+=(libsimavr-dev)
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "setup: installing Debian packages: ${need_apt[*]}"
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq gcc-avr avr-libc simavr libsimavr-dev >/dev/null
fi

python3 -m pip install -q --disable-pip-version-check -e '.[test,accel]' 2>&1 | grep -v "Running pip as the 'root' user" || true
python3 -c "import emulator, ground_station, protocol, plant, firmware"
# The compiled build (a few minutes the first time; skipped when up to date).
# Without it everything runs interpreted, ~2.5x slower; in CI it must succeed.
if ! python3 -m accel build; then
    if [ -n "${CI:-}" ]; then echo "setup: the compiled build failed" >&2; exit 1; fi
    echo "setup: WARNING: no compiled build; the emulator runs interpreted (slower)" >&2
fi
# pyenv needs to learn about the new console scripts (fcemu, fcgs).
if command -v pyenv >/dev/null 2>&1; then pyenv rehash; fi
echo "setup: done"
