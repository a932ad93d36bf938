#!/usr/bin/env bash
# The test command of README.md: installs what is missing, then runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
RISKFIELD_SETUP_MDBOOK=1 bash scripts/setup.sh
export SUMO_HOME="${SUMO_HOME:-/usr/share/sumo}"
# Code health first (cheap): rustfmt-clean, the Python extension and the fuzz targets included.
cargo fmt --all --check
(cd python && cargo fmt --check)
(cd fuzz && cargo fmt --check)
cargo build --release --workspace --bins
cargo test --release --workspace --no-fail-fast
# The guide builds, and so does the API documentation, without a warning.
PATH="$HOME/.cargo/bin:$PATH" mdbook build docs
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --workspace --quiet
# The Python package: built into .venv, then its tests (TraCI loops, sumo-gui under Xvfb).
bash scripts/python-setup.sh
.venv/bin/python -m pytest -q python/tests
# The Ray launcher on a local Ray cluster (its own venv, .venv-ray/).
bash scripts/test-ray.sh
# clippy-clean, every target of every crate (the Python extension shares the root's target
# folder as scripts/python-setup.sh does; the fuzz targets build without the fuzzer's
# instrumentation here).
cargo clippy --workspace --all-targets --quiet -- -D warnings
(cd python && CARGO_TARGET_DIR=../target cargo clippy --all-targets --quiet -- -D warnings)
(cd fuzz && CARGO_TARGET_DIR=../target/fuzz cargo clippy --all-targets --quiet -- -D warnings)
