#!/usr/bin/env bash
# Grid search of the classical controller's gains on the TRAINING set only
# (never F_test), as documented in the README. Prints mean return over all
# training formations per (kp, kd); the best pair is the default in
# config/eval.toml.
set -euo pipefail
bin=${SWARMGATE:-target/release/swarmgate}
seeds=${SEEDS:-10}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
printf '%6s %6s %10s\n' kp kd mean_return
for kp in 0.5 1 2 4 6 8 12 16; do
  for kd in 1 2 4 6 8 10 12 16; do
    printf '[classical]\nkp = %s\nkd = %s\n' "$kp" "$kd" > "$tmp/c.toml"
    "$bin" eval --set train --policy classical --seeds "$seeds" --config "$tmp/c.toml" --out "$tmp/out" --no-plots >/dev/null 2>&1
    python3 -c "import json,sys; r=json.load(open('$tmp/out/eval.json'))['rows']; print('%6s %6s %10.1f' % ('$kp','$kd', sum(x['mean_return'] for x in r)/len(r)))"
  done
done
