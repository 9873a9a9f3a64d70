#!/usr/bin/env bash
# A short fuzz smoke run for CI: builds every `cargo fuzz` target and runs
# each for FUZZ_SECS (default 15) from an empty corpus, so a change that
# makes the parser, the router or a protocol machine panic on network input
# is caught here. The long runs (10 million executions per target) are
# done by hand; see fuzz/README.md.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
secs=${FUZZ_SECS:-15}
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --quiet
# cargo-fuzz passes nightly-only flags; the machine's stable toolchain
# accepts them with RUSTC_BOOTSTRAP. No sanitizer: overflow and debug
# assertions stay on, and the build is a third of an ASan one.
export RUSTC_BOOTSTRAP=1
cargo fuzz build -s none
# `fuzz-smoke.sh build` only builds (CI builds at low priority beside the
# tests, then runs the targets after them).
[ "${1:-}" = build ] && exit 0
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for t in $(cargo fuzz list); do
  mkdir -p "$work/$t"
  # -print_final_stats gives the execution count; a crash fails the run.
  cargo fuzz run -s none "$t" "$work/$t" -- -max_total_time="$secs" -print_final_stats=1 2>"$work/$t.log" \
    || { tail -50 "$work/$t.log"; echo "fuzz target $t failed"; exit 1; }
  echo "fuzz $t: $(grep -m1 'stat::number_of_executed_units' "$work/$t.log" | awk '{print $2}') executions in ${secs} s, no crash"
done
