#!/usr/bin/env bash
# One evaluation of the MRI-to-MRI objective Φ_MSE(θ) (seed 000 §2.4), chained from the tools:
#   scene(θ) ─ fem-solve ─▶ nodal u ─ fem-warp ─▶ T_m, model-simulated supine (+ labels)
#   model-simulated supine vs acquired supine ─ reg-affine, reg-ffd (NMI, breast mask) ─▶ T_r
#   reg-decompose(T_m, T_r, prone fibroglandular voxels) ─▶ Φ_MSE = mean |T_r|²
# Usage: mri2mri-eval.sh MODEL_DIR THETA_BREAST_PA THETA_MUSCLE_PA OUT_DIR REPORT_JSON
# MODEL_DIR holds what mri2mri.sh prepared: mesh.msh, scene.env (scene constants), ffd.env
# (registration settings and VOLUNTEER_DIR: phantom/ and acquired_supine.nii.gz).
# Exits non-zero (no REPORT_JSON) when the FE solve or the registration fails.
set -euo pipefail
model="$1"; theta_b="$2"; theta_m="$3"; out="$4"; report="$5"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
mkdir -p "$out"
model="$(cd "$model" && pwd)"
# shellcheck source=/dev/null
source "$model/ffd.env"
vol="$VOLUNTEER_DIR"
"$here/mri2mri-scene.sh" "$model" "$theta_b" "$theta_m" "$out" > "$out/scene.json"
t0=$(date +%s.%N)
fem-solve --quiet "$out/scene.json" --report "$out/fem_report.json"
t1=$(date +%s.%N)
fem-warp --quiet --mesh "$out/u.vtu" --prone-grid "$vol/phantom/prone.nii.gz" --output-forward "$out/Tm.nii.gz" \
  --supine-grid "$vol/acquired_supine.nii.gz" --image "$vol/phantom/prone.nii.gz" --output-image "$out/sim_supine.nii.gz" \
  --labels "$vol/phantom/prone_labels.nii.gz" --output-labels "$out/sim_labels.nii.gz" --report "$out/warp_report.json"
t2=$(date +%s.%N)
# The image-shape misfit (no registration): mean squared difference of the Gaussian-smoothed
# (σ 6 mm) model-simulated and acquired supine images over the field of view, relative to fat (800).
# It sees the deformed breast outline at any θ, so it has a wide basin; stage 1 of mri2mri.sh
# minimises it to start Φ_MSE (whose registration has a limited capture range) near its minimum.
shape=$("$PY" - "$out/sim_supine.nii.gz" "$vol/acquired_supine.nii.gz" <<'PY'
import sys, nibabel as nib, numpy as np
from scipy.ndimage import gaussian_filter
a, b = nib.load(sys.argv[1]), nib.load(sys.argv[2])
sig = 6.0 / np.abs(np.diag(a.affine[:3, :3]))
d = gaussian_filter(np.asarray(a.dataobj, np.float64), sig) - gaussian_filter(np.asarray(b.dataobj, np.float64), sig)
print(f"{np.mean((d / 800.0) ** 2):.9g}")
PY
)
# CPU (user + system) of this evaluation's tools so far: the children's line of bash's `times`.
cpu() { times > "$out/times.txt"; }
cpu_seconds() { awk 'function s(t){split(t, p, /[ms]/); return p[1] * 60 + p[2]} NR == 2 {print s($1) + s($2)}' "$out/times.txt"; }
if [[ "${MRI2MRI_REGISTER:-1}" == 0 ]]; then
  cpu
  echo "{\"shape_mse\": $shape, \"fe_seconds\": $(awk -v a="$t0" -v b="$t1" 'BEGIN{print b-a}'), \"cpu_seconds\": $(cpu_seconds)}" > "$report.tmp"
  mv "$report.tmp" "$report"
  exit 0
fi
# The registration ignores the pectoral muscle and everything outside the deformed breast (seed 000 §2.3).
"$PY" "$here/label_mask.py" "$out/sim_labels.nii.gz" "$out/ffd_mask.nii.gz" 1 2 3 6
reg-affine --quiet --fixed "$out/sim_supine.nii.gz" --moving "$vol/acquired_supine.nii.gz" --fixed-mask "$out/ffd_mask.nii.gz" \
  --output-transform "$out/Tr_affine.txt" --report "$out/affine_report.json" ${AFFINE_ARGS:-}
# shellcheck disable=SC2086
reg-ffd --quiet --fixed "$out/sim_supine.nii.gz" --moving "$vol/acquired_supine.nii.gz" --fixed-mask "$out/ffd_mask.nii.gz" \
  --init "$out/Tr_affine.txt" --output-field "$out/Tr.nii.gz" --report "$out/ffd_report.json" $FFD_ARGS
t3=$(date +%s.%N)
reg-decompose --quiet --model "$out/Tm.nii.gz" --residual "$out/Tr.nii.gz" --labels "$vol/phantom/prone_labels.nii.gz" \
  --label 2 --table "$out/table3.md" --report "$out/decompose.json" > /dev/null
cpu
"$PY" - "$out/decompose.json" "$report" "$t0" "$t1" "$t2" "$t3" "$shape" "$(cpu_seconds)" <<'PY'
import json, os, sys
d = json.load(open(sys.argv[1]))
t0, t1, t2, t3 = (float(v) for v in sys.argv[3:7])
r = {"phi_mse_mm2": d["phi_mse_mm2"], "mean_tr_mm": d["T_r"]["magnitude"]["mean_mm"], "shape_mse": float(sys.argv[7]),
     "fe_seconds": t1 - t0, "warp_seconds": t2 - t1, "registration_seconds": t3 - t2, "cpu_seconds": float(sys.argv[8])}
tmp = sys.argv[2] + ".tmp"
json.dump(r, open(tmp, "w"))
os.replace(tmp, sys.argv[2])
PY
