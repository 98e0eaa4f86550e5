#!/usr/bin/env bash
# Quick start, part 2: installs what carpus needs (scripts/setup.sh), configures build/ (Release) if
# needed, builds everything and runs the whole test suite with ctest; then the same suite again in a
# second build folder instrumented with AddressSanitizer + UndefinedBehaviorSanitizer
# (-DCARPUS_SANITIZE=ON, every report fatal: halt_on_error, -fno-sanitize-recover=all). Prints the
# output of failing tests only, then ctest's summary line of each run (the sanitizer run's last);
# exits non-zero when a build step or a test of either run fails. Idempotent. Extra arguments go to
# both ctest runs (e.g. -R Cli).
# Environment: CARPUS_BUILD_DIR (default build), CARPUS_JOBS (default 2),
#   CARPUS_SANITIZE_TESTS (default 1; 0 skips the sanitizer build and run, e.g. for a quick local run),
#   CARPUS_SANITIZE_BUILD_DIR (default build-sanitize),
#   CARPUS_SANITIZE_EXCLUDE (ctest -E regex of tests left out of the sanitizer run; default: none,
#   the whole suite runs; docs/reliability.md).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# Configure and build helpers: carpus_setup, carpus_configure, carpus_configure_sanitize, carpus_build.
source scripts/build_common.sh

summary_pattern='tests passed, [0-9]+ tests? failed out of|No tests were found'

# run_ctest LOG ARGS...: runs ctest on $CARPUS_BUILD_DIR, shows failures, and leaves the summary line
# in $summary for the caller to print after its timing line (so the output ends with it); returns
# ctest's status.
run_ctest() {
  local log="$1" status
  shift
  set +e
  ctest --test-dir "$CARPUS_BUILD_DIR" --output-on-failure -j"$CARPUS_JOBS" "$@" >"$log" 2>&1
  status=$?
  set -e
  # Everything but the per-test progress lines and the summary (so failures and their output show).
  grep -v -E "^ *Start +[0-9]+: |^ *[0-9]+/[0-9]+ Test +#[0-9]+: .* Passed|$summary_pattern" "$log" \
    | sed -e '/^$/N;/^\n$/D' | grep -v -E '^Test project |^Total Test time|^Internal ctest changing into directory' || true
  summary=$(grep -E "$summary_pattern" "$log" | tail -n 1 || true)
  if [ -z "$summary" ]; then
    summary="ctest failed with status $status before reporting a summary (see $log)"
    [ "$status" -ne 0 ] || status=1
  fi
  return "$status"
}

carpus_setup
status=0
start=$SECONDS
carpus_configure
carpus_build all
echo "carpus: running the tests (log: $CARPUS_BUILD_DIR/ctest.log)"
run_ctest "$CARPUS_BUILD_DIR/ctest.log" "$@" || status=$?
echo "carpus: Release build and tests: $((SECONDS - start)) s"
echo "$summary"

if [ "${CARPUS_SANITIZE_TESTS:-1}" != "0" ]; then
  start=$SECONDS
  CARPUS_BUILD_DIR="${CARPUS_SANITIZE_BUILD_DIR:-build-sanitize}"
  carpus_configure_sanitize
  carpus_build all
  exclude=()
  [ -n "${CARPUS_SANITIZE_EXCLUDE:-}" ] && exclude=(-E "$CARPUS_SANITIZE_EXCLUDE")
  echo "carpus: running the tests under ASan + UBSan (log: $CARPUS_BUILD_DIR/ctest.log)"
  # Any sanitizer report ends the process with a non-zero status, so the test fails.
  # detect_leaks: GoogleTest executables and the CLI must not leak either.
  export ASAN_OPTIONS="halt_on_error=1:abort_on_error=1:detect_leaks=1:strict_string_checks=1${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
  export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1${UBSAN_OPTIONS:+:$UBSAN_OPTIONS}"
  sanitize_status=0
  run_ctest "$CARPUS_BUILD_DIR/ctest.log" "${exclude[@]}" "$@" || sanitize_status=$?
  [ "$sanitize_status" -eq 0 ] || status=$sanitize_status
  echo "carpus: sanitizer build and tests: $((SECONDS - start)) s"
  echo "$summary"
fi
exit "$status"
