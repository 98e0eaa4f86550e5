#!/usr/bin/env bash
# Installs the Debian 12 packages carpus needs, when they are missing.
# Idempotent: prints nothing and exits 0 when everything is present.
# Runs as root, or through sudo when not root.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config
  libeigen3-dev libembree-dev libopenmesh-dev libtbb-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev nlohmann-json3-dev libstb-dev
  libsuitesparse-dev libopenblas-dev
)
if [ "${CARPUS_WITH_PYTHON:-1}" = "1" ]; then
  PACKAGES+=(pybind11-dev python3-dev python3-numpy python3-pytest python3-distributed)
fi
# clang + its sanitizer/libFuzzer runtimes: the fuzz targets (scripts/fuzz.sh). The sanitizer run of
# scripts/test.sh uses GCC's ASan/UBSan (libasan, libubsan come with build-essential).
if [ "${CARPUS_WITH_SANITIZERS:-0}" = "1" ] || [ "${CARPUS_WITH_FUZZERS:-0}" = "1" ]; then
  PACKAGES+=(clang-14 libclang-rt-14-dev)
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "carpus setup: need root or sudo to install: ${missing[*]}" >&2; exit 1; fi
fi
echo "carpus setup: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
