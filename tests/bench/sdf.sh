#!/usr/bin/env bash
# Distance-field benchmark: regfem's bench-sdf and its peers on the same inputs, side by side.
#   tests/bench/sdf.sh [BIN_DIR] [RUNS]      (defaults: build/bin, 3)
# Installs the peers (python3-openvdb, python3-scipy) through scripts/setup.sh --bench.
# Prints wall-clock and CPU time (all threads) for every case and the load average: the
# machine is shared, so compare the ratios of one run. BENCH_SDF_ARGS passes options
# (--quick, --no-scaling) to bench-sdf. A few minutes on 2 idle cores.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
bin="${1:-$root/build/bin}"
runs="${2:-3}"
"$root/scripts/setup.sh" --bench
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "start: $(uptime)"
stdbuf -oL "$bin/bench-sdf" --runs "$runs" --out "$work" ${BENCH_SDF_ARGS:-}
# The system python has the Debian packages (a pyenv shim may shadow it).
py="${REGFEM_PYTHON:-/usr/bin/python3}"
[[ -x "$py" ]] || py=python3
"$py" "$here/sdf_peers.py" "$work" "$runs"
echo "end: $(uptime)"
