#!/usr/bin/env bash
# regfem vs CalculiX (calculix-ccx) on the gravity-loaded half-ellipsoid breast of issue 5:
# same mesh, C3D4 vs tet4, NEO HOOKE, NLGEOM, *DLOAD GRAV, both on one thread, niced (-n 5).
# CalculiX runs once (minutes on n=32); regfem runs REPEAT times per configuration (median):
#   default      the solver defaults: first load step 0.5, intermediate steps to 1e-3 relative
#                residual (the λ = 1 state still converges to 1e-6: hyperelastic equilibrium is
#                path independent, so the intermediate states only seed the next step)
#   strict       the session-2 defaults: first step 0.25, tolerance 1e-6 on every step
# Prints max |u|, nodal differences, wall and CPU seconds side by side, the CPU ratios, and the
# load average before and after. The machine is shared and noisy: read the CPU-time ratio.
#   tests/bench/fem.sh [BUILD_DIR] [N] [REPEAT]     N=32: 98,304 tets (the issue's ~100k)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=${1:-$here/../../build}
n=${2:-32}
repeat=${3:-3}
command -v ccx >/dev/null || bash "$here/../../scripts/setup.sh" --bench
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cores=$(nproc)
# OMP_THREAD_LIMIT: CHOLMOD (SuiteSparse 5.12) hard-codes num_threads(4) in the parallel loops of
# its supernodal factorisation, so without the limit a "one-thread" regfem run spins three more
# OpenMP threads (13 % more CPU measured on n=32). The limit holds both programs to one thread.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 OMP_THREAD_LIMIT=1
echo "== before: $(uptime | sed 's/.*load/load/'), $cores cores"
echo "== regfem tet4 (defaults) vs CalculiX C3D4, n=$n, 1 thread"
nice -n 5 "$build/bin/bench-fem" --n "$n" --ccx --work "$work" | tee "$work/ccx_run.txt" | grep -v "^  step"
ccx_cpu=$(sed -n 's/^calculix C3D4: .* \([0-9.]*\) s cpu$/\1/p' "$work/ccx_run.txt")
ccx_umax=$(sed -n 's/^calculix C3D4: max|u| \([0-9.]*\) mm.*/\1/p' "$work/ccx_run.txt")
run() {  # label bench-fem options...
  local label=$1; shift
  nice -n 5 "$build/bin/bench-fem" --n "$n" --repeat "$repeat" "$@" > "$work/$label.txt"
  grep -v "^  step" "$work/$label.txt" | sed -n '2,$p'
  awk -v c="$ccx_cpu" -v cu="$ccx_umax" -v l="$label" '/^regfem/ {
      for (i = 1; i <= NF; ++i) { if ($i == "cpu") cpu = $(i - 2); if ($i == "max|u|") u = $(i + 1) }
      printf "   %s: cpu %.2f s vs CalculiX %.2f s: %.1fx less CPU; max|u| %.4f vs %.4f mm (%.4f%%)\n",
             l, cpu, c, c / cpu, u, cu, 100 * (u - cu) / cu }' "$work/$label.txt"
}
echo "== regfem tet4, defaults, median of $repeat"
run default
echo "== regfem tet4, strict (--initial-step 0.25 --intermediate-tolerance 1e-6), median of $repeat"
run strict --initial-step 0.25 --intermediate-tolerance 1e-6
echo "== after: $(uptime | sed 's/.*load/load/')"
