#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI tests) in release
# mode. This is the README's test command; .ci/run calls it and nothing else.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --release --workspace --locked
