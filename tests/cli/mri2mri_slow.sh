#!/usr/bin/env bash
# The MRI-to-MRI chain (pipelines/mri2mri.sh, preset ci) end to end on the tiny phantom volunteer,
# then its extremes on the volunteer it made: θ at a box corner, an FE solve that fails inside the
# optimiser, a supine field of view smaller than the breast, and a mesh that does not cover the image.
# Bounds are the measured figures of the ci preset with margin (docs/mri2mri.md).
set -euo pipefail
bin="$1"; scratch="$2"; src="$3"
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
if ! "$PY" -c "import nibabel, numpy, scipy" 2>/dev/null; then echo "skip: python3 nibabel/numpy/scipy missing"; exit 0; fi
rm -rf "$scratch"; mkdir -p "$scratch"
export PATH="$bin:$PATH"
P="$src/pipelines"
out="$scratch/run"
bash "$P/mri2mri.sh" --preset ci --no-extra --volunteers v1 --shape-evaluations 6 --max-evaluations 2 --no-figures "$out" \
  2> "$scratch/log.txt" || { tail -20 "$scratch/log.txt"; exit 1; }
M="$out/v1/model"
"$PY" - "$out" <<'PY'
import json, sys
out = sys.argv[1]
m = out + "/v1/model"
tb, tm, TB, TM = (float(x) for x in open(m + "/theta.txt").read().split())
# Stage 1 (shape misfit) lands near θ_true; stage 2 (2 evaluations) cannot move it far.
# Measured on the current main: θ* −5.6 % / −0.4 %, Φ 0.64 mm², T vs truth 0.82 mm (docs/mri2mri.md).
assert abs(tb - TB) / TB < 0.15, (tb, TB)
assert abs(tm - TM) / TM < 0.25, (tm, TM)
rows = json.load(open(m + "/fit/evaluations.json"))
assert rows and all(r["ok"] for r in rows), rows
# Every evaluation records its wall and CPU time; the search its stop reason and CPU.
for r in rows:
    o = json.load(open(r["dir"] + "/objective.json"))
    assert o["cpu_seconds"] > 0 and o["fe_seconds"] > 0 and o["registration_seconds"] > 0, o
assert json.load(open(m + "/fit/report.json"))["details"]["stop_reason"], "no stop reason"
assert float(open(m + "/fit/cpu_seconds.txt").read()) > 0
obj = json.load(open(m + "/final/objective.json"))
assert 0 <= obj["phi_mse_mm2"] < 2.0, obj          # no extra deformation: |T_r| small
tot = json.load(open(m + "/final/total_error.json"))["field"]
assert tot["mean_mm"] < 2.0, tot                    # T = T_r ∘ T_m against the true motion
d = json.load(open(m + "/final/decompose.json"))
assert d["T_m"]["magnitude"]["mean_mm"] > 10, d     # a real prone→supine motion was modelled
summary = open(out + "/summary-model.md").read()
for key in ("Table 1", "Table 2", "Table 3", "verification"):
    assert key in summary, key
PY

# θ at a box corner (soft breast, stiff muscle): the FE solve and the registration still succeed.
bash "$P/mri2mri-eval.sh" "$M" 75 750 "$scratch/corner" "$scratch/corner/objective.json" > "$scratch/corner.log" 2>&1
"$PY" -c "import json,math,sys; r=json.load(open(sys.argv[1])); assert math.isfinite(r['phi_mse_mm2']), r" "$scratch/corner/objective.json"

# An FE solve that fails inside the optimiser (θ_breast 8 Pa: the solve cannot reach full gravity;
# 20 Pa solves since the cutback fix):
# the evaluation is recorded as failed with fem-solve's message and the search stops cleanly.
mkdir -p "$scratch/fail"
if reg-optimise --quiet --param theta_breast=5:10:8 --param theta_muscle=150:250:190 \
    --evaluate "$P/mri2mri-eval.sh $M {theta_breast} {theta_muscle} {dir} {report}" --objective phi_mse_mm2 \
    --work-dir "$scratch/fail" --table "$scratch/fail/table.md" --report "$scratch/fail/report.json" \
    --max-evaluations 3 --on-failure stop > "$scratch/fail/best.txt" 2> "$scratch/fail/err.txt"; then
  echo "an optimisation whose only evaluation failed must exit non-zero"; exit 1
fi
grep -q "failed" "$scratch/fail/table.md"
grep -q "cannot continue past load factor" "$scratch/fail/eval-000/log.txt"
test ! -e "$scratch/fail/eval-000/objective.json"   # no partial report
test "$(wc -l < "$scratch/fail/err.txt")" -eq 1

# Supine field of view smaller than the breast: crop the acquired image to its caudal half (z).
W2="$scratch/cropped"; mkdir -p "$W2" "$scratch/cropped_model"
ln -s "$out/v1/phantom" "$W2/phantom"
"$PY" - "$out/v1/acquired_supine.nii.gz" "$W2/acquired_supine.nii.gz" <<'PY'
import sys, nibabel as nib, numpy as np
img = nib.load(sys.argv[1])
d = np.asarray(img.dataobj)
nz = d.shape[2] // 2 + 2
nib.save(nib.Nifti1Image(d[:, :, :nz].copy(), img.affine), sys.argv[2])
PY
for f in mesh.msh scene.env slide_nodes.json; do cp "$M/$f" "$scratch/cropped_model/"; done
sed "s|^VOLUNTEER_DIR=.*|VOLUNTEER_DIR=\"$W2\"|" "$M/ffd.env" > "$scratch/cropped_model/ffd.env"
read -r tb tm _ < "$M/theta.txt"
bash "$P/mri2mri-eval.sh" "$scratch/cropped_model" "$tb" "$tm" "$scratch/crop" "$scratch/crop/objective.json" > "$scratch/crop.log" 2>&1
"$PY" - "$scratch/crop" "$out/v1/model/final" "$out/v1/phantom/prone_labels.nii.gz" <<'PY'
import json, math, sys
import nibabel as nib, numpy as np
crop, full, labels = sys.argv[1:4]
r = json.load(open(crop + "/objective.json"))
assert math.isfinite(r["phi_mse_mm2"]) and r["phi_mse_mm2"] < 8.0, r
w = json.load(open(crop + "/warp_report.json"))
# The deformed mesh extends past the cropped grid, and the grid has voxels outside the mesh.
assert 0 < w["supine_voxels_outside_deformed_mesh"] < w["supine_voxels"], w
# Mesh not covering the image: the prone grid holds chest wall and air the mesh leaves out; the
# forward field there follows the identity policy: exactly zero in (nearly all of) the chest wall (label 5) and
# finite everywhere, while the meshed breast moves.
u = np.asarray(nib.load(full + "/Tm.nii.gz").dataobj)[..., 0, :]
lab = np.asarray(nib.load(labels).dataobj)
assert np.isfinite(u).all()
still = (np.abs(u[lab == 5]).max(axis=-1) == 0).mean()
assert still > 0.9, still
assert np.linalg.norm(u[lab == 2], axis=-1).mean() > 10
PY
echo "mri2mri chain: ok"
