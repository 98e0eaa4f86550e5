#!/usr/bin/env bash
# Builds the libFuzzer targets of fuzz/ (clang-14, ASan + UBSan) in build-fuzz/ and runs each for a
# while, then prints one line per target: executions, corpus size, and crashes / timeouts / out-of-
# memory inputs found (saved in build-fuzz/artifacts/). Exits non-zero when any target found one.
#   scripts/fuzz.sh                 # every target, 60 s each
#   scripts/fuzz.sh 300 fuzz_mesh_ply fuzz_motion
#   scripts/fuzz.sh --list          # the target names
# Seeds: fuzz/seeds/<kind>/ (from data/generators and the small files the tests write); the growing
# corpus stays in build-fuzz/corpus/<target>/. To replay one input: build-fuzz/fuzz/<target> FILE.
# Environment: CARPUS_FUZZ_BUILD_DIR (default build-fuzz), CARPUS_JOBS (default 2),
# CARPUS_FUZZ_SECONDS (default 60, or the first argument), CARPUS_FUZZ_NO_BUILD=1 (run the targets
# already built, e.g. while the others still build).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

dir="${CARPUS_FUZZ_BUILD_DIR:-build-fuzz}"
jobs="${CARPUS_JOBS:-2}"
seconds="${CARPUS_FUZZ_SECONDS:-60}"
list=0
if [ "${1:-}" = "--list" ]; then list=1; shift; fi
if [[ "${1:-}" =~ ^[0-9]+$ ]]; then seconds="$1"; shift; fi
wanted=("$@")

if [ "${CARPUS_FUZZ_NO_BUILD:-0}" != "1" ]; then
CARPUS_WITH_FUZZERS=1 CARPUS_WITH_PYTHON=0 ./scripts/setup.sh
CC_BIN="${CARPUS_FUZZ_CC:-clang-14}" CXX_BIN="${CARPUS_FUZZ_CXX:-clang++-14}"
mkdir -p "$dir"
if [ ! -f "$dir/CMakeCache.txt" ]; then
  echo "carpus fuzz: configuring $dir ($CXX_BIN, libFuzzer + ASan + UBSan)"
fi
if ! cmake -S . -B "$dir" -DCMAKE_C_COMPILER="$CC_BIN" -DCMAKE_CXX_COMPILER="$CXX_BIN" \
    -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g -DNDEBUG" \
    -DCMAKE_CXX_FLAGS="-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer" \
    -DCARPUS_BUILD_FUZZERS=ON -DCARPUS_BUILD_TESTS=OFF -DCARPUS_BUILD_BENCH=OFF -DCARPUS_BUILD_PYTHON=OFF \
    -DCARPUS_BUILD_APPS=OFF >"$dir/configure.log" 2>&1; then
  tail -n 30 "$dir/configure.log" >&2
  echo "carpus fuzz: configuring failed (log: $dir/configure.log)" >&2
  exit 1
fi
echo "carpus fuzz: building the fuzzers with $jobs jobs (log: $dir/build-fuzzers.log)"
if ! cmake --build "$dir" --target fuzzers -j"$jobs" >"$dir/build-fuzzers.log" 2>&1; then
  grep -E -A5 '(error|fatal error):|undefined reference' "$dir/build-fuzzers.log" | head -n 60 >&2 || true
  echo "carpus fuzz: build failed (log: $dir/build-fuzzers.log)" >&2
  exit 1
fi
fi  # CARPUS_FUZZ_NO_BUILD

targets=()
for exe in "$dir"/fuzz/fuzz_*; do
  [ -x "$exe" ] && [ -f "$exe" ] && targets+=("$(basename "$exe")")
done
if [ "$list" = 1 ]; then printf '%s\n' "${targets[@]}"; exit 0; fi
if [ ${#wanted[@]} -gt 0 ]; then targets=("${wanted[@]}"); fi

# fuzz_mesh_obj -> obj, fuzz_pose_json -> pose_json, ...
kind_of() { local k="${1#fuzz_}"; echo "${k#mesh_}"; }

mkdir -p "$dir/artifacts" "$dir/logs"
status=0
printf '%-20s %10s %8s %8s  %s\n' target execs exec/s corpus result
for t in "${targets[@]}"; do
  exe="$dir/fuzz/$t"
  [ -x "$exe" ] || { echo "carpus fuzz: no target $t (see --list)" >&2; status=1; continue; }
  kind=$(kind_of "$t")
  corpus="$dir/corpus/$t"
  mkdir -p "$corpus"
  seeds=()
  [ -d "fuzz/seeds/$kind" ] && seeds+=("fuzz/seeds/$kind")
  [ -d "fuzz/regressions/$kind" ] && seeds+=("fuzz/regressions/$kind")
  log="$dir/logs/$t.log"
  set +e
  # -malloc_limit_mb: one allocation above it is reported as an out-of-memory input (an unchecked
  # count from a header); -timeout: one input taking longer is a hang.
  ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:allocator_may_return_null=0" \
  UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1" \
    "$exe" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
      -max_len=65536 -print_final_stats=1 -artifact_prefix="$dir/artifacts/$t-" \
      "$corpus" "${seeds[@]}" >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -E '^stat::number_of_executed_units' "$log" | awk '{print $2}' | tail -n 1)
  rate=$(grep -E '^stat::average_exec_per_sec' "$log" | awk '{print $2}' | tail -n 1)
  size=$(find "$corpus" -type f | wc -l)
  if [ "$rc" -eq 0 ]; then
    result="ok"
  else
    status=1
    artifact=$(grep -oE "Test unit written to [^ ]+" "$log" | tail -n 1 | sed 's/Test unit written to //')
    reason=$(grep -m1 -oE 'ERROR: (AddressSanitizer|libFuzzer|UndefinedBehaviorSanitizer|LeakSanitizer)[^(]*|runtime error: .*|unexpected exception.*' "$log" || true)
    result="FAILED (${reason:-exit $rc}) input: ${artifact:-?} log: $log"
  fi
  printf '%-20s %10s %8s %8s  %s\n' "$t" "${execs:-?}" "${rate:-?}" "$size" "$result"
done
exit "$status"
