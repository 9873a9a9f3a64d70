#!/usr/bin/env bash
# Trains the shipped models with fixed seeds: the tuned preset is
# the default model per sensor, the paper and paper-relative presets are
# kept for comparison (both on the library's training formations, as the
# paper trains).
# Writes models/{localization,landmarks}.safetensors (tuned) and
# models/paper-{localization,landmarks}.safetensors, each with its per-episode
# CSV, learning-curve PNG and JSON summary beside it. Two runs at a time.
#
# Each tuned model is an ensemble of two networks trained side by side (one
# per core; member k is the lone run of seed 1 + k), whose agents decide by
# the members' summed Q values. They train on generated formations
# (generator seed 1000) and each member keeps the checkpoint that does best
# on generated validation formations (seed 2000); each episode's formation is
# moved up to 100 m and turned by a quarter turn. The held-out set (seed
# 9100, scripts/heldout.sh) is not used here. F_test is not used either.
#
# models/light-{localization,landmarks}.safetensors are the light models for
# large swarms: the tuned recipe with the 128-64-32 network
# (config/tuned-light.json) and one member, a seventh of the multiply-adds a
# decision.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/swarmgate
mkdir -p models
tuned=(--preset tuned --set gen:all:1000:100 --validation-set gen:all:2000:20
  --randomise-shift 100 --randomise-turns --seed 1 --members 2)
"$bin" train "${tuned[@]}" --sensor localization --out models/localization.safetensors
"$bin" train "${tuned[@]}" --sensor landmarks --out models/landmarks.safetensors
light=(--preset config/tuned-light.json --set gen:all:1000:100 --validation-set gen:all:2000:20
  --randomise-shift 100 --randomise-turns --seed 1 --members 1)
"$bin" train "${light[@]}" --sensor localization --out models/light-localization.safetensors
"$bin" train "${light[@]}" --sensor landmarks --out models/light-landmarks.safetensors
"$bin" train --preset paper --sensor localization --seed 1 --out models/paper-localization.safetensors &
"$bin" train --preset paper --sensor landmarks --seed 1 --out models/paper-landmarks.safetensors &
wait
"$bin" train --preset paper-relative --sensor localization --seed 1 --out models/paper-relative-localization.safetensors &
"$bin" train --preset paper-relative --sensor landmarks --seed 1 --out models/paper-relative-landmarks.safetensors &
wait
