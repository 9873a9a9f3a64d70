#!/usr/bin/env bash
# Regenerates the README's results section: every F_test
# formation, both sensors, random / classical / paper and paper-relative
# (greedy, as the paper flies them) / tuned (greedy, and as deployed: with
# decision-time rollouts over 10 s) / oracle, over
# the same 10 fixed-seed episodes; trajectory figures of the shipped agent on
# the figure-eight and the infeasible star; learning curves. Nothing in the
# section is typed by hand: this script writes it between the markers.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/swarmgate
seeds=${SEEDS:-10}
mkdir -p docs/results docs/figures
for s in localization landmarks; do
  "$bin" eval --set test --seeds "$seeds" --sensor "$s" \
    --policy "random,classical,models/paper-$s.safetensors@greedy,models/paper-relative-$s.safetensors@greedy,models/$s.safetensors@greedy,models/$s.safetensors,oracle" \
    --oracle-cache target/oracle-cache --out "docs/results/$s" > /dev/null
  for f in figure-eight-5 acute-star-5; do
    # The shipped agent as deployed (its label goes on to name the rollouts).
    cp docs/results/"$s"/traj_"${f}"_tuned__"${s}"___rollout_*.png "docs/figures/agent_${s}_${f}.png"
  done
  rm -f docs/results/"$s"/*.png
  # Learning curves are written by training (scripts/train-models.sh) and
  # not committed beside the models; the committed copies stay otherwise.
  for pair in "$s:tuned" "paper-$s:paper" "paper-relative-$s:paper-relative"; do
    stem=${pair%%:*} preset=${pair##*:}
    if [ -f "models/$stem.png" ]; then cp "models/$stem.png" "docs/figures/curve_${preset}_$s.png"; fi
  done
done
python3 scripts/splice_results.py
