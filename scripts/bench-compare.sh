#!/usr/bin/env bash
# Side-by-side benchmark of this checkout against an earlier revision, in one
# run on the same machine: the DQN update and decision (criterion,
# `benches/agent.rs`) alternating twice, then `benches/sitl_load.rs` (lockstep
# throughput at 5, 50 and 250 vehicles, CPU, discovery and round trip at 250)
# for each. Usage: scripts/bench-compare.sh REV  (e.g. a commit or tag).
# The revision is built in a worktree with its own target directory, so
# neither build disturbs the other.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?usage: scripts/bench-compare.sh REV}
base=${BENCH_BASE_DIR:-/tmp/swarmgate-bench-base}
secs=${SITL_LOAD_SECS:-15}
filter=${AGENT_FILTER:-paper_localization|tuned_localization}
rm -rf "$base" && git worktree prune
git worktree add -f "$base" "$rev" >/dev/null
trap 'git worktree remove --force "$base" >/dev/null 2>&1 || true' EXIT
echo "== building $rev and this checkout (release)"
(cd "$base" && CARGO_TARGET_DIR="$base-target" cargo bench --no-run --bench agent --bench sitl_load >/dev/null 2>&1)
cargo bench --no-run --bench agent --bench sitl_load >/dev/null 2>&1
bin() { ls "$1"/release/deps/"$2"-* | grep -v '\.d$' | head -1; }
ba=$(bin "$base-target" agent); aa=$(bin target agent)
bs=$(bin "$base-target" sitl_load); as=$(bin target sitl_load)
for round in 1 2; do
  echo "== round $round, agent, $rev"; (cd "$base" && "$ba" --bench --measurement-time 5 --warm-up-time 2 "$filter" 2>&1 | grep -E '^dqn|time:')
  echo "== round $round, agent, this checkout"; "$aa" --bench --measurement-time 5 --warm-up-time 2 "$filter" 2>&1 | grep -E '^dqn|time:'
done
echo "== sitl_load, $rev"; (cd "$base" && SITL_LOAD_SECS=$secs "$bs" --bench)
echo "== sitl_load, this checkout"; SITL_LOAD_SECS=$secs "$as" --bench
