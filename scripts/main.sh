#!/usr/bin/env bash
# The main job of README.md: installs what is missing, builds, and runs the night-course
# demonstration. Output goes to ${OUT:-out/main}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
cargo build --release -p riskfield-cli
rf=target/release/riskfield
out="${OUT:-out/main}"
mkdir -p "$out"
$rf course export --scenario sumo-scenarios/night-course --out "$out/course.json"
$rf simulate --course "$out/course.json" --params 0.544,16.349,0,1.416,40.782 \
    --preview 1.2 --steps 2400 --seed 1 --out "$out/model-trial.csv"
$rf sumo run --scenario sumo-scenarios/night-course --params 0.544,16.349,0,1.416,40.782 \
    --preview 1.2 --seed 1 --out "$out/sumo-run"
echo "main: results in $out"
