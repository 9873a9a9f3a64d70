#!/usr/bin/env bash
# The held-out benchmark: 120 generated formations (generator seed 9100, all
# six families, regenerated in memory from the seed), both shipped tuned
# agents greedy and with decision-time rollouts (@rollout, 2 candidates), the
# paper and paper-relative agents against random, classical and the oracle,
# two episodes per formation. Reported once per shipped model: nothing is
# chosen on it. Writes docs/results/heldout/ (summary.md, eval.md, eval.csv,
# eval.json, score_distribution.png). The oracle's episodes are cached in
# target/oracle-cache, so a second run (same settings) pays only for the
# policies. A cold run took 1,551 s on an AMD EPYC (Zen 4) 2-core machine,
# about half of it the rollout rows; 704 s without them on an earlier one.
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
