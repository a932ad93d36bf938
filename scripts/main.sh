#!/usr/bin/env bash
# The main job of README.md: installs what is missing, builds, and runs the paper's study on
# the SUMO night course. Output goes to ${OUT:-out/study}; open report.md there.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
cargo build --release -p riskfield-cli
out="${OUT:-out/study}"
target/release/riskfield study --scenario sumo-scenarios/night-course --out "$out" "$@"
echo "main: report in $out/report.md"
