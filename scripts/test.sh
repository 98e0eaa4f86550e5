#!/usr/bin/env bash
# Quick start, part 2: installs what carpus needs (scripts/setup.sh), configures build/ (Release) if
# needed, builds everything and runs the whole test suite with ctest. Prints the output of failing
# tests only, then ctest's summary line last; exits non-zero when a build step or a test fails.
# Idempotent. Extra arguments go to ctest (e.g. -R Cli).
# Environment: CARPUS_BUILD_DIR (default build), CARPUS_JOBS (default 2).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# --- configure and build (the same in scripts/demo.sh and scripts/test.sh)
CARPUS_BUILD_DIR="${CARPUS_BUILD_DIR:-build}"
CARPUS_JOBS="${CARPUS_JOBS:-2}"

carpus_setup() {
  ./scripts/setup.sh
}

# Configures $CARPUS_BUILD_DIR as a Release build, or refreshes an existing Release configuration
# (cheap; picks up layers whose folders gained sources).
carpus_configure() {
  local cache="$CARPUS_BUILD_DIR/CMakeCache.txt" args=()
  if [ -f "$cache" ] && grep -q '^CMAKE_BUILD_TYPE:STRING=Release$' "$cache"; then
    args=()
  else
    args=(-DCMAKE_BUILD_TYPE=Release)
    echo "carpus: configuring $CARPUS_BUILD_DIR (Release)"
  fi
  mkdir -p "$CARPUS_BUILD_DIR"
  if ! cmake -S . -B "$CARPUS_BUILD_DIR" "${args[@]}" >"$CARPUS_BUILD_DIR/configure.log" 2>&1; then
    tail -n 40 "$CARPUS_BUILD_DIR/configure.log" >&2
    echo "carpus: configuring failed (log: $CARPUS_BUILD_DIR/configure.log)" >&2
    return 1
  fi
}

# carpus_build TARGET: builds one target (or "all") with $CARPUS_JOBS jobs; the output goes to a
# log, of which only errors (or a count of warnings) are shown.
carpus_build() {
  local target="$1" log="$CARPUS_BUILD_DIR/build-$1.log"
  echo "carpus: building $target with $CARPUS_JOBS jobs (log: $log)"
  if ! cmake --build "$CARPUS_BUILD_DIR" --target "$target" -j"$CARPUS_JOBS" >"$log" 2>&1; then
    grep -E -A5 '(error|fatal error):|Error [0-9]+|undefined reference' "$log" | head -n 60 >&2 || tail -n 40 "$log" >&2
    echo "carpus: building $target failed (log: $log)" >&2
    return 1
  fi
  local warnings
  warnings=$(grep -c 'warning:' "$log" || true)
  if [ "$warnings" -gt 0 ]; then
    echo "carpus: $warnings compiler warnings (see $log)"
  fi
}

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
