#!/usr/bin/env bash
# Quick start, part 2: installs what carpus needs (scripts/setup.sh), configures build/ (Release) if
# needed, builds everything and runs the whole test suite with ctest. Prints the output of failing
# tests only, then ctest's summary line last; exits non-zero when a build step or a test fails.
# Idempotent. Extra arguments go to ctest (e.g. -R Cli).
# Environment: CARPUS_BUILD_DIR (default build), CARPUS_JOBS (default 2).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# Configure and build helpers: carpus_setup, carpus_configure, carpus_build TARGET.
source scripts/build_common.sh

carpus_setup
carpus_configure
carpus_build all

log="$CARPUS_BUILD_DIR/ctest.log"
echo "carpus: running the tests (log: $log)"
set +e
ctest --test-dir "$CARPUS_BUILD_DIR" --output-on-failure -j"$CARPUS_JOBS" "$@" >"$log" 2>&1
status=$?
set -e
summary_pattern='tests passed, [0-9]+ tests? failed out of|No tests were found'
# Everything but the per-test progress lines and the summary (so failures and their output show).
grep -v -E "^ *Start +[0-9]+: |^ *[0-9]+/[0-9]+ Test +#[0-9]+: .* Passed|$summary_pattern" "$log" \
  | sed -e '/^$/N;/^\n$/D' | grep -v -E '^Test project |^Total Test time|^Internal ctest changing into directory' || true
summary=$(grep -E "$summary_pattern" "$log" | tail -n 1 || true)
if [ -z "$summary" ]; then
  summary="ctest failed with status $status before reporting a summary (see $log)"
  [ "$status" -ne 0 ] || status=1
fi
echo "$summary"
exit "$status"
