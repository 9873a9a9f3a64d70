#!/usr/bin/env bash
# The held-out benchmark: 120 generated formations (generator seed 9100, all
# six families, regenerated in memory from the seed), both shipped tuned
# agents greedy (@greedy) and as deployed, with decision-time rollouts over
# 10 s (2 candidates, each also held; as the SITL flies them), the paper
# and paper-relative agents (greedy, as the paper flies them) against
# random, classical and the oracle, two
# episodes per formation. Reported once per shipped model: nothing is
# chosen on it. Writes docs/results/heldout/ (summary.md, eval.md, eval.csv,
# eval.json, score_distribution.png).
#
# The oracle's episodes are read from the committed cache
# docs/results/heldout/oracle-cache (keyed by the formation's sampled slot
# positions bit for bit, every setting, the planner's revision and the
# episode seed; a changed formation or setting misses and is computed), so
# a run pays for the policies only. ORACLE_CACHE=DIR names another cache
# (an empty one recomputes the oracle: the whole run then took 582 s
# instead of 198 s on an idle 2-core AMD EPYC).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/swarmgate
set=${HELDOUT_SET:-gen:all:9100:120}
out=docs/results/heldout
mkdir -p "$out"
"$bin" eval --set "$set" --seeds "${SEEDS:-2}" --config config/heldout.toml \
  --policy "random,classical,models/paper-localization.safetensors@greedy,models/paper-landmarks.safetensors@greedy,models/paper-relative-localization.safetensors@greedy,models/paper-relative-landmarks.safetensors@greedy,models/localization.safetensors@greedy,models/landmarks.safetensors@greedy,models/localization.safetensors,models/landmarks.safetensors,oracle" \
  --oracle-cache "${ORACLE_CACHE:-$out/oracle-cache}" --no-plots --out "$out"
