#!/usr/bin/env bash
# Trains the shipped models with fixed seeds: the tuned preset is
# the default model per sensor, the paper preset is kept for comparison.
# Writes models/{localization,landmarks}.safetensors (tuned) and
# models/paper-{localization,landmarks}.safetensors, each with its per-episode
# CSV, learning-curve PNG and JSON summary beside it. Two runs at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/swarmgate
mkdir -p models
"$bin" train --preset tuned --sensor localization --seed 1 --out models/localization.safetensors &
"$bin" train --preset tuned --sensor landmarks --seed 1 --out models/landmarks.safetensors &
wait
"$bin" train --preset paper --sensor localization --seed 1 --out models/paper-localization.safetensors &
"$bin" train --preset paper --sensor landmarks --seed 1 --out models/paper-landmarks.safetensors &
wait
