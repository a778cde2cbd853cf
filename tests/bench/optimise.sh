#!/usr/bin/env bash
# Benchmark: regfem's bounded search (NLopt BOBYQA, COBYLA, Nelder-Mead, Subplex through
# reg::minimise_bounded) against scipy.optimize (Powell and Nelder-Mead with bounds) on the
# same analytic stand-ins for Φ_MSE(θ) (see tests/bench/bench-optimise.cpp). Evaluations are
# what costs (each is an FE solve + registration), so the figures are evaluations and θ error.
# Usage: tests/bench/optimise.sh [BIN_DIR]
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
BIN=${1:-$HERE/../../build/bin}
PY=${REGFEM_PYTHON:-/usr/bin/python3}
"$PY" -c 'import scipy' 2>/dev/null || "$HERE/../../scripts/setup.sh" --bench
echo "== regfem (reg::minimise_bounded, defaults: xtol_rel 1e-3, ftol_rel 1e-6, start 250 Pa)"
"$BIN/bench-optimise" --quiet
echo "-- with ftol_rel 1e-4 (the default before this bench: stops early where Φ hardly sees θ_muscle)"
"$BIN/bench-optimise" --quiet --ftol 1e-4
echo
echo "== scipy.optimize.minimize $("$PY" -c 'import scipy; print(scipy.__version__)') (xtol 1e-3 relative, ftol 1e-4, same start and box)"
"$PY" - <<'PYEOF'
import numpy as np
from scipy.optimize import minimize
problems = [("bowl", 106, 190, 1.0, 0.0), ("flat-muscle", 106, 190, 0.01, 0.0),
            ("noisy", 106, 190, 1.0, 1e-4), ("at-bound", 40, 190, 1.0, 0.0)]
def phi(p, t):
    _, tb, tm, w, rip = p
    a, b = np.log(t[0] / tb), np.log(t[1] / tm)
    bowl = a * a + w * b * b + 0.5 * np.sqrt(w) * a * b
    return 4.0 * (bowl + rip * np.sin(40.0 * t[0] / tb) * np.cos(35.0 * t[1] / tm)) + 1.0
print("%-12s %-12s %6s %14s %14s %10s  %s" % ("objective", "algorithm", "evals", "breast err %", "muscle err %", "Phi", "stop"))
for p in problems:
    for method, opts in (("Powell", {"xtol": 1e-3, "ftol": 1e-4, "maxfev": 60}),
                         ("Nelder-Mead", {"xatol": 0.25, "fatol": 1e-4, "maxfev": 60})):
        n = [0]
        def f(t):
            n[0] += 1
            return phi(p, t)
        r = minimize(f, [250.0, 250.0], method=method, bounds=[(50, 600), (50, 600)], options=opts)
        wb = max(p[1], 50.0)
        wm = p[2] * np.exp(-0.5 * np.sqrt(p[3]) * np.log(wb / p[1]) / (2 * p[3]))  # box minimiser
        print("%-12s %-12s %6d %14.3f %14.3f %10.6f  %s" % (p[0], method.lower(), n[0], 100 * abs(r.x[0] - wb) / wb,
              100 * abs(r.x[1] - wm) / wm, r.fun, r.message if isinstance(r.message, str) else r.message))
PYEOF
