#!/usr/bin/env bash
# Fuzzes every decoder and parser (issue 15, item 1; see fuzz/README.md): builds the
# workspace, then runs `seg-fuzz run` on every target with FUZZ_INPUTS mutated inputs
# each (default 10^7: hours; the test suite runs 10^4 per target). Exits non-zero when
# any input panicked or broke an oracle (1), used more than 1 s of CPU (3), or had more
# than 1 GiB allocated at once (4); each such input is saved as
# fuzz/crashes/<target>/<hash> and `seg-fuzz repro <target> <file>` replays it.
#
#   scripts/fuzz.sh                              # every target, 10^7 inputs each
#   FUZZ_INPUTS=100000 scripts/fuzz.sh 'cdr-*'   # the CDR targets, 10^5 inputs each
#   scripts/fuzz.sh launch set --seed 7          # arguments go to `seg-fuzz run`
#   nice -n 19 scripts/fuzz.sh                   # on a shared machine
#
# Needs libtorch (the checkpoint target links seg-nets): run scripts/setup.sh once on a
# fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
FUZZ_INPUTS=${FUZZ_INPUTS:-10000000}
# The whole workspace, as setup.sh builds it: a `cargo build -p seg-fuzz` would resolve
# features differently and rebuild dependencies for nothing.
cargo build --workspace --all-targets
BIN=${CARGO_TARGET_DIR:-target}/debug
start=$(date +%s)
status=0
"$BIN/seg-fuzz" run --inputs "$FUZZ_INPUTS" "$@" || status=$?
echo "[fuzz] done in $(( $(date +%s) - start )) s, exit status $status"
exit "$status"
