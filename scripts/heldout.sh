#!/usr/bin/env bash
# The held-out benchmark: 120 generated formations (generator seed 9100, all
# six families, regenerated in memory from the seed), both shipped tuned
# agents, the paper and paper-relative agents against random, classical and the oracle, two
# episodes per formation. Reported once per shipped model: nothing is chosen
# on it. Writes docs/results/heldout/ (summary.md, eval.md, eval.csv,
# eval.json, score_distribution.png). The oracle's episodes are cached in
# target/oracle-cache, so a second run (new models, same settings) costs
# seconds. A cold run takes 704 s on this project's current 2-core machine
# (1,342 s before the oracle's diamond bound; 763 s on an earlier machine
# with one-network agents and the disc bound).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/swarmgate
set=${HELDOUT_SET:-gen:all:9100:120}
out=docs/results/heldout
mkdir -p "$out"
"$bin" eval --set "$set" --seeds "${SEEDS:-2}" --config config/heldout.toml \
  --policy "random,classical,models/paper-localization.safetensors,models/paper-landmarks.safetensors,models/paper-relative-localization.safetensors,models/paper-relative-landmarks.safetensors,models/localization.safetensors,models/landmarks.safetensors,models/localization.safetensors@rollout,models/landmarks.safetensors@rollout,oracle" \
  --oracle-cache target/oracle-cache --no-plots --out "$out"
