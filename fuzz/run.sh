#!/usr/bin/env bash
# Runs the three fuzz targets one after another, each for SECONDS (default 600), on one core,
# with seed corpora: fuzz/seeds/log_line (classical, CAN FD, remote and error lines), the DBCs
# of tests/ and ../shared/dbc-corpus (copied into the gitignored fuzz/corpus, never committed),
# and, for `frames`, nothing (it starts from libFuzzer's own inputs).
# Needs nightly and cargo-fuzz: `rustup toolchain install nightly`, `cargo install cargo-fuzz`.
# Prints each target's last status line; a crash leaves its input in fuzz/artifacts/<target>/
# and makes the script exit 1.
set -euo pipefail
cd "$(dirname "$0")"
secs=${1:-600}
mkdir -p corpus/log_line corpus/dbc_text corpus/frames
cp seeds/log_line/* corpus/log_line/
find ../tests -name '*.dbc' -exec cp {} corpus/dbc_text/ \;
if [ -d ../../shared/dbc-corpus/opendbc ]; then
  find ../../shared/dbc-corpus/opendbc -name '*.dbc' -size -64k -exec cp {} corpus/dbc_text/ \;
fi
failed=()
for t in log_line dbc_text frames; do
  echo "== $t: ${secs} s"
  rc=0
  cargo +nightly fuzz run "$t" "corpus/$t" -- -max_total_time="$secs" -print_final_stats=1 \
    >"corpus/$t.log" 2>&1 || rc=$?
  grep -E '^#[0-9]+ +DONE|^stat::number_of_executed_units|crash|panicked' "corpus/$t.log" || true
  [ "$rc" -eq 0 ] || failed+=("$t (exit $rc)")
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "failed: ${failed[*]}; inputs in fuzz/artifacts/" >&2
  exit 1
fi
