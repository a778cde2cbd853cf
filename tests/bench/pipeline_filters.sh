#!/usr/bin/env bash
# Benchmark: the small filters of the MRI-to-MRI pipeline against the same computation in
# numpy/scipy, on a 256 x 256 x 64 grid of 0.684 x 0.684 x 2.5 mm voxels (the seed's supine MRI):
#   - reg-decompose (Table 3 / Phi_MSE: d_m = u_m(p), d_r = u_r(p + d_m) by trilinear sampling)
#     vs numpy + scipy.ndimage.map_coordinates(order=1): time, and the largest difference of the
#     table's figures (mean, std of |d|, x, y, z for T, T_m, T_r; Phi_MSE). The grid is chosen
#     so that every p + d_m lies inside u_r's grid (outside it regfem takes T_r as identity,
#     scipy's mode="nearest" would clamp);
#   - reg-synth's ramp-shift field vs its closed form in numpy: time and max |difference|;
#   - reg-synth's Rician noise vs numpy's: time, and the mean and std over a flat region
#     against the Rician prediction (the bias field is left out so the statistics are known).
# Prints the median wall time of 3 runs and the CPU time (user+sys) of the median run; the
# machine is shared, so quote the ratios. Usage: tests/bench/pipeline_filters.sh [BIN_DIR]
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
BIN=${1:-$HERE/../../build/bin}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
PY=${REGFEM_PYTHON:-/usr/bin/python3}
"$PY" -c 'import scipy, nibabel' 2>/dev/null || "$HERE/../../scripts/setup.sh" --bench
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores"

"$PY" -W ignore - "$W" <<'PYEOF'
import sys, numpy as np, nibabel as nib
out = sys.argv[1]
shape, sp = (256, 256, 64), np.array([0.684, 0.684, 2.5])
A = np.diag(list(sp) + [1.0]); A[:3, 3] = [-87.0, -90.0, -80.0]
i, j, k = np.meshgrid(*[np.arange(s, dtype=np.float64) for s in shape], indexing="ij")
x, y, z = (A[r, r] * v + A[r, 3] for r, v in enumerate((i, j, k)))
def save(d, name, intent=None, dtype=np.float32):
    img = nib.Nifti1Image(np.asarray(d, dtype), A)
    img.header.set_sform(A, 1); img.header.set_qform(A, 1)
    if intent: img.header.set_intent(intent)
    nib.save(img, out + "/" + name)
# T_m: a smooth gravity-like sag (up to ~25 mm), T_r: a few-mm residual.
um = np.stack([3 * np.sin(y / 40.0), -25 * np.exp(-((x / 60) ** 2 + (z / 70) ** 2)), 4 * np.cos(x / 50.0)], -1)
ur = np.stack([1.5 * np.sin(z / 30.0), 0.8 * np.cos(x / 25.0), 2.0 * np.sin(y / 35.0)], -1)
save(um[:, :, :, None, :], "um.nii.gz", 1006)
save(ur[:, :, :, None, :], "ur.nii.gz", 1006)
lab = ((x / 55) ** 2 + (y / 45) ** 2 + (z / 60) ** 2 < 1).astype(np.int16) * 2
lab[((x / 55) ** 2 + (y / 45) ** 2 + (z / 60) ** 2 < 1.6) & (lab == 0)] = 1
save(lab, "labels.nii.gz", dtype=np.int16)
clean = np.full(shape, 400.0); clean[lab == 2] = 250.0
save(clean, "clean.nii.gz")
PYEOF

median3() { sort -n -k1 | sed -n 2p; }
timeit() {  # "wall cpu" of the median (by wall) of 3 runs of "$@"
  for _ in 1 2 3; do
    /usr/bin/time -f "%e %U %S" -o "$W/time" "$@" >/dev/null 2>&1 || { echo "FAILED: $*" >&2; exit 1; }
    awk '{printf "%.3f %.3f\n", $1, $2 + $3}' "$W/time"
  done | median3
}
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1fx", (a > 0 ? b / a : 0) }'; }
row() { printf "%-34s %8s %8s   %s\n" "$@"; }

# ---------------------------------------------------------------- reg-decompose vs numpy
cat >"$W/decompose.py" <<'PYEOF'
import sys, json, numpy as np, nibabel as nib
from scipy.ndimage import map_coordinates
d = sys.argv[1]
um = np.asarray(nib.load(d + "/um.nii.gz").dataobj, np.float64)[:, :, :, 0, :]
ur_img = nib.load(d + "/ur.nii.gz"); ur = np.asarray(ur_img.dataobj, np.float64)[:, :, :, 0, :]
lab = np.asarray(nib.load(d + "/labels.nii.gz").dataobj)
A = ur_img.affine; Ainv = np.linalg.inv(A)
idx = np.argwhere(lab == 2).astype(np.float64)
p = idx @ A[:3, :3].T + A[:3, 3]
dm = um[lab == 2]
q = p + dm
vox = (q @ Ainv[:3, :3].T + Ainv[:3, 3]).T
dr = np.stack([map_coordinates(ur[..., c], vox, order=1, mode="nearest") for c in range(3)], -1)
def stats(v):
    m = np.linalg.norm(v, axis=1)
    s = {"magnitude": [m.mean(), m.std()]}
    for c, n in enumerate("xyz"): s[n] = [v[:, c].mean(), v[:, c].std()]
    return s
json.dump({"T": stats(dm + dr), "T_m": stats(dm), "T_r": stats(dr),
           "phi": float((np.linalg.norm(dr, axis=1) ** 2).mean()), "voxels": int(len(p))}, open(sys.argv[2], "w"))
PYEOF
ours=$(timeit "$BIN/reg-decompose" --quiet --model "$W/um.nii.gz" --residual "$W/ur.nii.gz" --labels "$W/labels.nii.gz" --label 2 --report "$W/ours.json")
peer=$(timeit "$PY" -W ignore "$W/decompose.py" "$W" "$W/peer.json")
diff=$("$PY" - "$W/ours.json" "$W/peer.json" <<'PYEOF'
import sys, json
o, p = (json.load(open(f)) for f in sys.argv[1:3])
o = o.get("figures", o)
worst = abs(o["phi_mse_mm2"] - p["phi"])
for part in ("T", "T_m", "T_r"):
    for comp in ("magnitude", "x", "y", "z"):
        worst = max(worst, abs(o[part][comp]["mean_mm"] - p[part][comp][0]), abs(o[part][comp]["std_mm"] - p[part][comp][1]))
assert o["voxels"] == p["voxels"], (o["voxels"], p["voxels"])
print("%.2e" % worst)
PYEOF
)
echo
echo "reg-decompose vs numpy+scipy ($(awk 'NR==1' <<<"$diff") mm largest table difference)"
row "" "wall s" "cpu s" "ratio (wall, cpu)"
row "regfem reg-decompose" $ours ""
row "numpy + scipy map_coordinates" $peer "$(ratio ${ours% *} ${peer% *}) $(ratio ${ours#* } ${peer#* })"

# ---------------------------------------------------------------- ramp-shift field
cat >"$W/ramp.py" <<'PYEOF'
import sys, numpy as np, nibabel as nib
d = sys.argv[1]
ref = nib.load(d + "/clean.nii.gz"); A = ref.affine; shape = ref.shape
i, j, k = np.meshgrid(*[np.arange(s, dtype=np.float64) for s in shape], indexing="ij")
x = A[0, 0] * i + A[0, 3]
t = np.clip((x - 10.0) / (70.0 - 10.0), 0, 1); s = t * t * (3 - 2 * t)
u = np.zeros(shape + (1, 3), np.float32); u[..., 0, 2] = 4.0 * s
img = nib.Nifti1Image(u, A); img.header.set_intent(1006); nib.save(img, sys.argv[2])
PYEOF
ours=$(timeit "$BIN/reg-synth" --quiet --reference "$W/clean.nii.gz" --shift-direction 0 0 1 --amplitude 4 --ramp-direction 1 0 0 --start 10 --end 70 --output-field "$W/ramp_ours.nii.gz")
peer=$(timeit "$PY" -W ignore "$W/ramp.py" "$W" "$W/ramp_peer.nii.gz")
diff=$("$PY" -W ignore -c "
import sys, numpy as np, nibabel as nib
a, b = (np.asarray(nib.load(f).dataobj, np.float64) for f in sys.argv[1:3])
print('%.2e' % np.abs(a - b).max())" "$W/ramp_ours.nii.gz" "$W/ramp_peer.nii.gz")
echo
echo "reg-synth ramp-shift field vs numpy closed form ($diff mm max difference)"
row "" "wall s" "cpu s" "ratio (wall, cpu)"
row "regfem reg-synth --output-field" $ours ""
row "numpy" $peer "$(ratio ${ours% *} ${peer% *}) $(ratio ${ours#* } ${peer#* })"

# ---------------------------------------------------------------- degradation
cat >"$W/degrade.py" <<'PYEOF'
import sys, numpy as np, nibabel as nib
ref = nib.load(sys.argv[1]); f = np.asarray(ref.dataobj, np.float64); A = ref.affine
rng = np.random.default_rng(3)
out = np.sqrt((f + rng.normal(0, 12, f.shape)) ** 2 + rng.normal(0, 12, f.shape) ** 2)
nib.save(nib.Nifti1Image(out.astype(np.float32), A), sys.argv[2])
PYEOF
rician=$("$PY" -c "
import numpy as np
from scipy.special import i0e, i1e
A, s = 400.0, 12.0; v = A * A / (4 * s * s)
L = ((1 + 2 * v) * i0e(v) + 2 * v * i1e(v))  # Laguerre L_1/2(-A^2/2s^2), scaled
m = s * np.sqrt(np.pi / 2) * L
print('%.1f/%.1f' % (m, np.sqrt(2 * s * s + A * A - m * m)))")
ours=$(timeit "$BIN/reg-synth" --quiet --image "$W/clean.nii.gz" --noise 12 --bias 0 --seed 3 -o "$W/deg_ours.nii.gz")
peer=$(timeit "$PY" -W ignore "$W/degrade.py" "$W/clean.nii.gz" "$W/deg_peer.nii.gz")
stats=$("$PY" -W ignore -c "
import sys, numpy as np, nibabel as nib
c = np.asarray(nib.load(sys.argv[1]).dataobj, np.float64)
res = []
for f in sys.argv[2:4]:
    d = np.asarray(nib.load(f).dataobj, np.float64)
    m = c == 400.0
    res.append('%.1f/%.1f' % (d[m].mean(), d[m].std()))
print(' '.join(res))" "$W/clean.nii.gz" "$W/deg_ours.nii.gz" "$W/deg_peer.nii.gz")
echo
echo "reg-synth Rician noise (sigma 12) vs numpy; mean/std over the 400-intensity region: ours ${stats% *}, numpy ${stats#* }, Rician $rician"
row "" "wall s" "cpu s" "ratio (wall, cpu)"
row "regfem reg-synth --image" $ours ""
row "numpy" $peer "$(ratio ${ours% *} ${peer% *}) $(ratio ${ours#* } ${peer#* })"
