#!/usr/bin/env bash
# Configures and builds regfem into build/ (Release, warnings as errors).
# REGFEM_BUILD_DIR and REGFEM_CMAKE_ARGS override the defaults.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${REGFEM_BUILD_DIR:-$root/build}"
jobs="${REGFEM_JOBS:-$(nproc)}"
launcher=()
# Paths relative to the checkout let a second clone (CI) reuse this machine's compiler cache.
export CCACHE_BASEDIR="$root"
# Debug builds (the sanitizer job) put the build directory into the objects; without this a
# fresh clone in another directory would miss the cache (only debug-info paths differ).
export CCACHE_NOHASHDIR=true
if command -v ccache >/dev/null; then launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache); fi
# shellcheck disable=SC2086
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DREGFEM_WERROR=ON "${launcher[@]}" ${REGFEM_CMAKE_ARGS:-} >/dev/null
# Show warnings and errors, not the progress lines; the build's own exit status decides.
set +e
cmake --build "$build" -j "$jobs" -- --no-print-directory > "$build/build.log" 2>&1
status=$?
set -e
grep -vE '^\[ *[0-9]+%\]|^Consolidate compiler|^Scanning dependencies|^Built target' "$build/build.log" | head -200 || true
if [[ $status -ne 0 ]]; then
  echo "build: FAILED in $build (full log: $build/build.log)" >&2
  exit "$status"
fi
