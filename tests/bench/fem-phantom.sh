#!/usr/bin/env bash
# The prone→supine phantom FE solve of pipelines/mri2mri.sh (volunteer v1, demo preset: 2x2x4 mm
# voxels, 10 mm cells, θ = (106, 190) Pa), step by step with wall and CPU times, so that the FE
# solve can be profiled without the rest of the pipeline. The scene comes from the pipeline's
# own pipelines/mri2mri-scene.sh.
#   tests/bench/fem-phantom.sh [BUILD_DIR] [WORK_DIR] [extra fem-solve options...]
# Reuses WORK_DIR's phantom and mesh when present (delete them to re-time those steps).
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
  local t0 t1; t0=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$W/.time" "$@"
  t1=$(date +%s.%N)
  read -r us ss < "$W/.time"
  awk -v l="$1" -v w="$(echo "$t1 - $t0" | bc)" -v u="$us" -v s="$ss" 'BEGIN{printf "%-12s wall %7.2f s  cpu %7.2f s\n", l, w, u+s}' | sed "s|$build/bin/||"
}
echo "== phantom prone→supine FE ($(nproc) cores, OMP_NUM_THREADS=${OMP_NUM_THREADS:-unset}; $(uptime | sed 's/.*load/load/'))"
[[ -f "$W/phantom/prone_labels.nii.gz" ]] || timed "$build/bin/reg-phantom" --quiet -o "$W/phantom" --seed 11 \
  --voxel-size 2 2 4 --breast-radii 60 55 --projection 60 --fibroglandular-fraction 0.30
[[ -f "$W/mesh.msh" ]] || timed "$build/bin/fem-mesh" --quiet "$W/phantom/prone_labels.nii.gz" -o "$W/mesh.msh" \
  --labels-keep 1 2 3 4 6 --cell-size 10 --facet-size 10 --facet-distance 2 --report "$W/mesh_report.json"
"$PY" - "$W" 0.30 8 > "$W/scene.env" <<'PY'
import sys, nibabel as nib, numpy as np
w, fgf, slide = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
img = nib.load(w + "/phantom/prone.nii.gz")
a = img.affine; n = np.array(img.shape[:3])
lo = a[:3, 3]; hi = a[:3, 3] + np.diag(a[:3, :3]) * (n - 1)
sp = np.abs(np.diag(a[:3, :3]))
print(f"BULK_RATIO=50")
print(f"BREAST_DENSITY={(1 - fgf) * 928 + fgf * 1035:.1f}")
print(f"SLIDING_SURFACE=interface_0_4")
print(f"STERNAL_X=0"); print(f"AXILLARY_X={hi[0]:.3f}")
print(f"AXILLARY_SLIDE_X={slide}"); print("AXILLARY_SLIDE_Y=0")
print(f"MEDIAL_X={lo[0] + 0.75 * sp[0]:.3f}")
print(f"CAUDAL_Z={lo[2] + 0.75 * sp[2]:.3f}"); print(f"CRANIAL_Z={hi[2] - 0.75 * sp[2]:.3f}")
PY
mkdir -p "$W/truth"
"$root/pipelines/mri2mri-scene.sh" "$W" 106 190 "$W/truth" > "$W/truth/scene.json"
timed "$build/bin/fem-solve" --quiet "$W/truth/scene.json" --report "$W/truth/fem_report.json" "$@"
"$PY" - "$W/truth/fem_report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); d = r.get("details", r)
keys = ["nodes", "elements", "dofs", "load_steps", "cutbacks", "factorisations", "analyse_seconds", "factor_seconds",
        "solve_seconds", "assembly_seconds", "max_displacement_mm"]
print("  " + ", ".join(f"{k} {d[k]:.4g}" if isinstance(d.get(k), float) else f"{k} {d.get(k)}" for k in keys if k in d))
print(f"  converged {r.get('converged')}, iterations {r.get('iterations')}, seconds {r.get('seconds', 0):.2f}")
PY
