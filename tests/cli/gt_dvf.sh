#!/usr/bin/env bash
# pipelines/gt-dvf.sh on a small synthetic dome (24³ grid, ~40 LDDMM landmarks): a normal case
# (record readable, u_gt zero outside the prone volume, tolerance met, attempts recorded) and the
# issue's extremes — a supine surface with holes, a tumour outside the prone volume (one clear
# line, no record), a landmark missing from one side (one clear line, no record), a tolerance
# that cannot be met (exit 3, record written with achieved_met = 0 and every attempt listed).
set -euo pipefail
python3() { "${REGFEM_PYTHON:-/usr/bin/python3}" "$@"; }
bin="$1"; scratch="$2"; src="$3"
rm -rf "$scratch"; mkdir -p "$scratch"; cd "$scratch"
if ! python3 -c "import h5py, nibabel, numpy, scipy" 2>/dev/null; then echo "skip: python3-h5py/nibabel/scipy missing"; exit 0; fi
export REGFEM_BIN="$bin"
python3 - <<'PY'
import numpy as np, nibabel as nib
R, rings = 50.0, 10
verts = [(0.0, R, 0.0)]; first = [0]       # dome along +y (anterior), base in the plane y = 0
for r in range(1, rings + 1):
    first.append(len(verts)); th = 0.5 * np.pi * r / rings
    for k in range(6 * r):
        ph = 2 * np.pi * k / (6 * r)
        verts.append((R * np.sin(th) * np.cos(ph), R * np.cos(th), R * np.sin(th) * np.sin(ph)))
faces = [(0, 1 + (k + 1) % 6, 1 + k) for k in range(6)]
for r in range(2, rings + 1):
    na, nb = 6 * (r - 1), 6 * r; ia = ib = 0
    while ia < na or ib < nb:
        a0, b0 = first[r - 1] + ia % na, first[r] + ib % nb
        if ib < nb and (ia >= na or (ib + 1) / nb <= (ia + 1) / na):
            faces.append((a0, first[r] + (ib + 1) % nb, b0)); ib += 1
        else:
            faces.append((a0, first[r - 1] + (ia + 1) % na, b0)); ia += 1
V = np.array(verts)
def warp(p):  # smooth prone→supine-like motion that vanishes at the base (y = 0)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    s = (y / R) ** 2
    return np.stack([x + 8 * s, y - 10 * s, z + 3 * s * np.cos(x / 40)], -1)
def ply(name, P, F):
    with open(name, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n"
                "element face %d\nproperty list uchar int vertex_indices\nend_header\n" % (len(P), len(F)))
        for p in P: f.write("%.9g %.9g %.9g\n" % tuple(p))
        for t in F: f.write("3 %d %d %d\n" % tuple(t))
ply("skin.ply", V, faces); ply("supine.ply", warp(V), faces)
# Supine surface with holes: drop the faces of two patches (not at the nipple or the base points).
c = V[np.array(faces)].mean(1)
holes = (np.linalg.norm(c - [25, 35, 20], axis=1) < 9) | (np.linalg.norm(c - [-25, 35, -20], axis=1) < 7)
ply("supine_holes.ply", warp(V), [f for f, h in zip(faces, holes) if not h])
# Prone volume: the half ball as a mask (1 mm voxels).
n = 110; aff = np.diag([1.0, 1.0, 1.0, 1.0]); aff[:3, 3] = [-55, -5, -55]
i, j, k = np.meshgrid(*[np.arange(v) for v in (n, 62, n)], indexing="ij")
x, y, z = i - 55.0, j - 5.0, k - 55.0
m = ((x * x + y * y + z * z < R * R) & (y > -3)).astype(np.uint8)
nib.save(nib.Nifti1Image(m, aff), "prone_mask.nii.gz")
lm = {"nipple": (0, R, 0), "tumour": (8, 25, 5), "base_medial": (-R, 0, 0), "base_lateral": (R, 0, 0),
      "base_cranial": (0, 0, R), "base_caudal": (0, 0, -R), "sternoclavicular_left": (-10, -2, 40),
      "sternoclavicular_right": (-30, -2, 40), "lower_sternum": (-20, -2, -40)}
def write(name, f, skip=()):
    with open(name, "w") as o:
        o.write("name,x,y,z\n")
        for kk, v in lm.items():
            if kk not in skip: o.write("%s,%.9g,%.9g,%.9g\n" % ((kk,) + tuple(f(np.array(v, float)))))
write("prone.csv", lambda p: p); write("supine.csv", warp)
write("supine_missing.csv", warp, skip=("base_caudal",))
lm["tumour"] = (8, 60, 5); write("prone_outside.csv", lambda p: p)
PY
gt=("$src/pipelines/gt-dvf.sh" --prone-volume prone_mask.nii.gz --prone-skin skin.ply --grid 24 --margin 8 --every 6)
# 1. Normal case.
bash "${gt[@]}" --case dome --supine-surface supine.ply --prone-landmarks prone.csv --supine-landmarks supine.csv \
  --attribute seed=3 --work w1 -o rec/dome.h5 2> log1.txt || { cat log1.txt; exit 1; }
# 2. Supine surface with holes.
bash "${gt[@]}" --case holes --supine-surface supine_holes.ply --prone-landmarks prone.csv --supine-landmarks supine.csv \
  --work w2 -o rec/holes.h5 2> log2.txt || { cat log2.txt; exit 1; }
PYTHONPATH="$src/pipelines" python3 - <<'PY'
import h5py, json, numpy as np
from dvf_dataset import DvfDataset
for name in ("dome", "holes"):
    ds = DvfDataset([f"rec/{name}.h5"])
    x, y = (np.asarray(v) for v in ds[0])
    assert x.shape == (2, 24, 24, 24) and y.shape == (3, 24, 24, 24), (x.shape, y.shape)
    a = ds.attributes(0)
    assert a["achieved_met"] == 1, a
    assert a["achieved_tumour_mm"] <= 1.0 and a["achieved_nipple_mm"] <= 2.0, a
    assert a["achieved_min_detj"] > 0, a
    tried = json.loads(a["tolerance_attempts"]); assert len(tried) == a["achieved_attempts"] >= 1
    with h5py.File(f"rec/{name}.h5") as f:
        g = f[name]; m = g["mask_p"][()] > 0; u = g["u_gt"][()]
        assert np.all(u[:, ~m] == 0), "u_gt must be zero outside the prone volume"
        assert np.abs(u[:, m]).max() > 3, "u_gt inside the volume is the warp"
        assert np.all(np.isfinite(u))
print("records ok")
PY
# 3. Tumour outside the prone volume: one line naming it, exit 1, no record.
if bash "${gt[@]}" --case out --supine-surface supine.ply --prone-landmarks prone_outside.csv --supine-landmarks supine.csv \
  -o rec/out.h5 2> err3.txt; then echo "tumour outside: expected failure"; exit 1; fi
test "$(wc -l < err3.txt)" -eq 1 || { cat err3.txt; exit 1; }
grep -q "tumour.*outside the prone volume" err3.txt; test ! -e rec/out.h5
# 4. A landmark missing from one side.
if bash "${gt[@]}" --case miss --supine-surface supine.ply --prone-landmarks prone.csv --supine-landmarks supine_missing.csv \
  -o rec/miss.h5 2> err4.txt; then echo "missing landmark: expected failure"; exit 1; fi
test "$(wc -l < err4.txt)" -eq 1 || { cat err4.txt; exit 1; }
grep -q "supine_missing.csv: missing landmark(s) base_caudal" err4.txt; test ! -e rec/miss.h5
# 5. A tolerance that cannot be met: exit 3, recorded as such with the attempts.
set +e
bash "${gt[@]}" --case strict --supine-surface supine.ply --prone-landmarks prone.csv --supine-landmarks supine.csv \
  --tumour-tolerance 1e-6 --nipple-tolerance 1e-6 --max-attempts 2 -o rec/strict.h5 2> err5.txt
rc=$?
set -e
test "$rc" -eq 3 || { echo "tolerance: exit $rc, expected 3"; cat err5.txt; exit 1; }
grep -q "tolerance not met" err5.txt
python3 - <<'PY'
import h5py, json
with h5py.File("rec/strict.h5") as f:
    a = dict(f["strict"].attrs)
assert a["achieved_met"] == 0 and a["achieved_attempts"] == 2, a
assert len(json.loads(a["tolerance_attempts"])) == 2
print("unmet tolerance recorded")
PY
echo "gt-dvf: ok"
