#!/usr/bin/env bash
# The prone→supine phantom FE solves of pipelines/mri2mri.sh (volunteer v1, demo preset: 3x3x5 mm
# voxels; the truth mesh at 7 mm cells and the model mesh at 10 mm, θ = (106, 190) Pa), step by
# step with wall and CPU times, so that the FE solve can be profiled without the rest of the
# pipeline. Meshes and scenes come from the pipeline's own helpers (mri2mri_prep.py,
# mri2mri-scene.sh). The machine is shared: read the CPU times.
#   tests/bench/fem-phantom.sh [BUILD_DIR] [WORK_DIR] [extra fem-solve options...]
# Reuses WORK_DIR's phantom and meshes when present (delete them to re-time those steps).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
W=${2:-$(mktemp -d)}
shift $(( $# >= 2 ? 2 : $# ))
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
mkdir -p "$W"
W=$(cd "$W" && pwd)
timed() {  # label command...
  local label=$1; shift
  local t0 t1; t0=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$W/.time" "$@"
  t1=$(date +%s.%N)
  read -r us ss < "$W/.time"
  awk -v l="$label" -v w="$(echo "$t1 - $t0" | bc)" -v u="$us" -v s="$ss" \
    'BEGIN{printf "%-16s wall %7.2f s  cpu %7.2f s\n", l, w, u+s}'
}
echo "== phantom prone→supine FE ($(nproc) cores, OMP_NUM_THREADS=${OMP_NUM_THREADS:-unset}; $(uptime | sed 's/.*load/load/'))"
[[ -f "$W/phantom/mesh_labels.nii.gz" ]] || {
  timed reg-phantom "$build/bin/reg-phantom" --quiet -o "$W/phantom" --seed 11 --voxel-size 3 3 5 --breast-radii 60 55 \
    --projection 60 --fibroglandular-fraction 0.30
  "$PY" "$root/pipelines/mri2mri_prep.py" mesh-labels "$W/phantom/prone_labels.nii.gz" "$W/phantom/mesh_labels.nii.gz"
}
for cell in 7 10; do
  M="$W/cell$cell"; mkdir -p "$M"
  [[ -f "$M/mesh.msh" ]] || timed "fem-mesh $cell mm" "$build/bin/fem-mesh" --quiet "$W/phantom/mesh_labels.nii.gz" \
    -o "$M/mesh.msh" --labels-keep 1 4 --cell-size "$cell" --facet-size "$cell" --facet-distance 3 --report "$M/mesh_report.json"
  "$PY" "$root/pipelines/mri2mri_prep.py" scene-env "$M" "$W" 0.30 8 50 > "$M/scene.env"
  "$root/pipelines/mri2mri-scene.sh" "$M" 106 190 "$M" > "$M/scene.json"
  timed "fem-solve $cell mm" "$build/bin/fem-solve" --quiet "$M/scene.json" --report "$M/fem_report.json" "$@"
  "$PY" - "$M/fem_report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); d = r["details"]
keys = ["nodes", "elements", "method", "load_steps", "cutbacks", "factorisations", "cg_iterations", "analyse_seconds",
        "factor_seconds", "solve_seconds", "residual_evaluations", "residual_seconds", "tangent_evaluations",
        "tangent_seconds", "max_displacement_mm"]
print("   " + ", ".join(f"{k} {d[k]:.4g}" if isinstance(d.get(k), float) else f"{k} {d.get(k)}" for k in keys if k in d))
print(f"   converged {r.get('converged')}, iterations {r.get('iterations')}, solver seconds {r.get('seconds', 0):.2f}")
PY
done
