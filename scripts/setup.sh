#!/usr/bin/env bash
# Installs what riskfield needs on a fresh Debian (bookworm) machine with Rust:
# SUMO 1.15 with its libsumo Python package, and Debian's CPython headers for the pyo3 bridge.
# Idempotent: does nothing that is already done.
set -euo pipefail

need=()
command -v sumo >/dev/null 2>&1 || need+=(sumo)
command -v netconvert >/dev/null 2>&1 || need+=(sumo)
[ -d /usr/share/sumo/tools ] || need+=(sumo-tools)
[ -f /usr/lib/x86_64-linux-gnu/libpython3.11.so ] || [ -n "$(ls /usr/lib/*/libpython3*.so 2>/dev/null)" ] || need+=(libpython3-dev)
[ -f /usr/include/python3.11/Python.h ] || [ -n "$(ls /usr/include/python3*/Python.h 2>/dev/null)" ] || need+=(python3-dev)
/usr/bin/python3 -c 'import libsumo' >/dev/null 2>&1 || need+=(sumo)
# The Python package (scripts/python-setup.sh): a venv of Debian's python3 with numpy; sumo-gui
# under a virtual X server for the --gui tests.
/usr/bin/python3 -c 'import ensurepip, venv' >/dev/null 2>&1 || need+=(python3-venv)
/usr/bin/python3 -c 'import numpy' >/dev/null 2>&1 || need+=(python3-numpy)
command -v xvfb-run >/dev/null 2>&1 || need+=(xvfb)
command -v xauth >/dev/null 2>&1 || need+=(xauth)
# plotters' text rendering links the system fontconfig and freetype.
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
[ -f /usr/include/fontconfig/fontconfig.h ] || need+=(libfontconfig1-dev)
[ -d /usr/include/freetype2 ] || need+=(libfreetype-dev)
[ -f /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need+=(fonts-dejavu-core)

if [ ${#need[@]} -gt 0 ]; then
    # shellcheck disable=SC2207
    uniq=($(printf '%s\n' "${need[@]}" | sort -u))
    echo "setup: installing ${uniq[*]}" >&2
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${uniq[@]}" >/dev/null
fi

export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
echo "setup: $(sumo --version 2>/dev/null | head -n 1)" >&2

# The second SUMO scenario, on a network this project did not draw (sumo-tools' highway).
"$(dirname "$0")/make-highway-scenario.sh"

# The user guide (docs/) is built with mdBook from crates.io, without its live-reload server.
# Only the test command builds the guide (it sets RISKFIELD_SETUP_MDBOOK=1); the main job does
# not need it (compiling mdBook took minutes of a fresh clone's main job).
if [ "${RISKFIELD_SETUP_MDBOOK:-0}" = 1 ] && ! command -v mdbook >/dev/null 2>&1 && [ ! -x "$HOME/.cargo/bin/mdbook" ]; then
    echo "setup: installing mdbook 0.5.4 (cargo install, a few minutes)" >&2
    cargo install mdbook --locked --version 0.5.4 --no-default-features --features search --quiet
fi

# The test command's code-health gates need rustfmt and clippy (in rustup's default profile;
# added here when a minimal toolchain lacks them).
if [ "${RISKFIELD_SETUP_MDBOOK:-0}" = 1 ] && command -v rustup >/dev/null 2>&1; then
    if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
        echo "setup: adding rustup components rustfmt and clippy" >&2
        rustup component add rustfmt clippy >&2
    fi
fi
