#!/usr/bin/env bash
# Set up a fresh machine for Hexamac: Debian's AVR toolchain and simulator
# (for the flash-equivalence tests), a virtual environment `.venv` on the
# distribution's CPython with this package and its test and accel extras, and
# the mypyc build of the hot modules (docs/accel.md).
#
# The interpreter: HEXAMAC_BASE_PYTHON if set, else Debian's /usr/bin/python3.
# Debian's is a statically linked build; the hover flew 1.4x faster
# on it than on a pyenv build of 3.11 (--enable-shared, no --enable-optimizations)
# on the same machine (docs/accel.md, "Which interpreter"). Any CPython >= 3.11
# works; only the speed differs.
#
# Safe to run again: it installs only what is missing and rebuilds only what
# changed. Afterwards: `.venv/bin/fcemu ...`, or `source .venv/bin/activate`.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
BASE_PY="${HEXAMAC_BASE_PYTHON:-/usr/bin/python3}"

need_apt=()
command -v avr-gcc >/dev/null 2>&1 || need_apt+=(gcc-avr)
[ -e /usr/lib/avr/include/avr/io.h ] || need_apt+=(avr-libc)
command -v simavr >/dev/null 2>&1 || need_apt+=(simavr)
[ -e /usr/include/simavr/sim_avr.h ] || need_apt+=(libsimavr-dev)
# sigrok-cli: tests/test_vcd_sigrok.py decodes the VCD trace's UART with it;
# tmux: tests/test_rc_keyboard.py drives the `fcgs rc` keyboard UI in it
command -v sigrok-cli >/dev/null 2>&1 || need_apt+=(sigrok-cli)
command -v tmux >/dev/null 2>&1 || need_apt+=(tmux)
if [ -z "${HEXAMAC_BASE_PYTHON:-}" ]; then
    # Debian's interpreter, its venv module and its headers (mypyc compiles against them)
    [ -x /usr/bin/python3 ] || need_apt+=(python3)
    /usr/bin/python3 -c "import ensurepip, venv" >/dev/null 2>&1 || need_apt+=(python3-venv)
    /usr/bin/python3 -c "import os, sysconfig; raise SystemExit(not os.path.exists(
        os.path.join(sysconfig.get_paths()['include'], 'Python.h')))" >/dev/null 2>&1 \
        || need_apt+=(python3-dev)
fi
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "setup: installing Debian packages: ${need_apt[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

"$BASE_PY" -c "import sys; assert sys.version_info >= (3, 11), sys.version" || {
    echo "setup: $BASE_PY is older than Python 3.11; set HEXAMAC_BASE_PYTHON" >&2
    exit 1
}
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c "import sys" >/dev/null 2>&1; then
    echo "setup: creating .venv on $("$BASE_PY" -c 'import sys; print(sys.executable, sys.version.split()[0])')"
    rm -rf .venv
    "$BASE_PY" -m venv .venv
fi
PY=.venv/bin/python
$PY -m pip install -q --disable-pip-version-check -e '.[test,accel]' 2>&1 \
    | grep -v "Running pip as the 'root' user" || true
$PY -c "import emulator, ground_station, protocol, plant, firmware"
# The compiled build (a few minutes the first time; skipped when up to date).
# Without it everything runs interpreted, ~2.5x slower; in CI it must succeed.
if ! $PY -m accel build; then
    if [ -n "${CI:-}" ]; then echo "setup: the compiled build failed" >&2; exit 1; fi
    echo "setup: WARNING: no compiled build; the emulator runs interpreted (slower)" >&2
fi
echo "setup: done (.venv/bin/fcemu, .venv/bin/fcgs; or: source .venv/bin/activate)"
