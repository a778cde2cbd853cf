#!/usr/bin/env bash
# Round trips through the reg- tools on analytic inputs (tests/cli/make_inputs.py):
#  - warping with an analytic field and then with its computed inverse restores the image
#    (correlation >= 0.99 inside);
#  - composing a field with its computed inverse gives |u| <= 0.05 mm inside;
#  - reg-jacobian of a quadratic field matches the analytic determinant to 1e-3;
#  - metrics of known shapes (TRE, Dice of shifted spheres, skin projection) and exact
#    whole-voxel warps, affine composition, landmark and mesh warps and their inverses.
# Usage: tools_roundtrip.sh BIN_DIR SCRATCH_DIR SOURCE_DIR
set -euo pipefail
BIN=$1 S=$2 SRC=$3
rm -rf "$S" && mkdir -p "$S"
source "$SRC/tests/cli/lib/python.bash"
D=$S/in O=$S/out
mkdir -p "$O"
"$PY" -W ignore "$SRC/tests/cli/make_inputs.py" "$D"
Q=--quiet
fail() { echo "FAIL: $*"; exit 1; }
check() {  # python expression over the given variables, must print OK
  "$PY" -W ignore - "$@" <<'PYEOF' || exit 1
import json, sys
import numpy as np, nibabel as nib
load = lambda p: np.asarray(nib.load(p).dataobj, dtype=np.float64)
kind = sys.argv[1]
a = sys.argv[2:]
def corr(x, y, m):
    x, y = x[m > 0], y[m > 0]
    return np.corrcoef(x, y)[0, 1]
if kind == "restore":
    m, w, back, mask = load(a[0]), load(a[1]), load(a[2]), load(a[3])
    c0, c1 = corr(m, w, mask), corr(m, back, mask)
    print("correlation with the original: warped %.5f, warped then inverse-warped %.5f" % (c0, c1))
    assert c1 >= 0.99 and c1 > c0, "inverse warp does not restore the image"
elif kind == "max_below":
    r = json.load(open(a[0]))
    print("|v o u| inside: max %.5f mm, RMSE %.5f mm" % (r["field"]["max_mm"], r["field"]["rmse_mm"]))
    assert r["field"]["max_mm"] <= float(a[1])
elif kind == "detj":
    det, ref, mask = load(a[0]), load(a[1]), load(a[2])
    err = np.abs(det - ref)[mask > 0].max()
    rep = json.load(open(a[3]))
    print("det J vs analytic inside: max error %.2e (min det J %.5f, analytic %.5f)" % (err, rep["min"], ref[mask > 0].min()))
    assert err <= 1e-3 and abs(rep["min"] - ref[mask > 0].min()) <= 1e-3
elif kind == "shift":
    m, w = load(a[0]), load(a[1])
    # T(x) = x + (2 voxels in x, -1 in y): W[i,j,k] = M[i+2, j-1, k]
    diff = np.abs(w[:-2, 1:, :] - m[2:, :-1, :]).max()
    print("whole-voxel translation, nearest: max difference %g" % diff)
    assert diff == 0
elif kind == "eval":
    r = json.load(open(a[0]))
    R, d = 12.0, 2.0
    dice_exact = np.pi * (4 * R + d) * (2 * R - d) ** 2 / 12 / (4.0 / 3 * np.pi * R ** 3)
    dice = [x for x in r["labels"]["dice"] if x["label"] == 1][0]["dice"]
    hd = [x for x in r["labels"]["surface_distance"] if x["label"] == 1][0]["hausdorff_mm"]
    cen = [x for x in r["labels"]["centroid_distance"] if x["label"] == 6][0]["distance_mm"]
    print("Dice %.4f (analytic %.4f), Hausdorff %.3f mm (2 mm shift), tumour centroid %.4f mm, skin projection %.4f mm, TRE mean %.4f mm"
          % (dice, dice_exact, hd, cen, r["skin_projection"]["skin_projection_distance_mm"], r["landmarks"]["mean_mm"]))
    assert abs(dice - dice_exact) < 0.02  # voxel-level boundary roughness at R = 12 voxels
    assert abs(hd - 2) < 1e-9 and abs(cen - 2) < 1e-9
    assert abs(r["skin_projection"]["skin_projection_distance_mm"] - 2) < 1e-9
    assert abs(r["landmarks"]["mean_mm"] - 2) < 1e-12 and abs(r["landmarks"]["max_mm"] - 3) < 1e-12
elif kind == "points_equal":
    import csv
    rows = lambda p: {r[0]: np.array([float(v) for v in r[1:4]]) for r in csv.reader(open(p)) if r and r[0] != "name"}
    x, y = rows(a[0]), rows(a[1])
    off = np.array([float(v) for v in a[2:5]])
    err = max(np.abs(x[k] + off - y[k]).max() for k in x)
    assert set(x) == set(y) and err < 1e-9, "landmarks differ by %g" % err
elif kind == "affine":
    m = np.loadtxt(a[0])
    t = np.eye(4); t[:3, 3] = [1.5, -2, 0.5]
    assert np.abs(m - t @ t).max() < 1e-12, m
print("OK")
PYEOF
}

# 1. warp by u, then by the computed inverse v: the image comes back.
"$BIN/reg-warp" $Q "$D/image.nii.gz" -t "$D/field.nii.gz" -o "$O/warped.nii.gz"
"$BIN/reg-invert" $Q "$D/field.nii.gz" -o "$O/inverse.nii.gz" --report "$O/inverse.json" --strict >/dev/null
"$BIN/reg-warp" $Q "$O/warped.nii.gz" -t "$O/inverse.nii.gz" --interpolation cubic -o "$O/restored.nii.gz"
check restore "$D/image.nii.gz" "$O/warped.nii.gz" "$O/restored.nii.gz" "$D/image_interior.nii.gz"

# 2. v ∘ u ≈ identity and u ∘ v ≈ identity inside: |u| <= 0.05 mm.
"$BIN/reg-compose" $Q "$O/inverse.nii.gz" "$D/field.nii.gz" -o "$O/v_u.nii.gz"
"$BIN/reg-eval" $Q --field "$O/v_u.nii.gz" --reference-field "$D/zero_field.nii.gz" --mask "$D/image_interior.nii.gz" \
  --report "$O/v_u.json" >/dev/null
check max_below "$O/v_u.json" 0.05
"$BIN/reg-compose" $Q "$D/field.nii.gz" "$O/inverse.nii.gz" --reference "$D/image.nii.gz" -o "$O/u_v.h5"
"$BIN/reg-eval" $Q --field "$O/u_v.h5" --reference-field "$D/zero_field.nii.gz" --mask "$D/image_interior.nii.gz" \
  --report "$O/u_v.json" >/dev/null
check max_below "$O/u_v.json" 0.05
# The chain given to reg-warp directly equals warping twice (composition order A o B).
"$BIN/reg-warp" $Q "$D/image.nii.gz" -t "$O/inverse.nii.gz" -t "$D/field.nii.gz" -o "$O/restored_chain.nii.gz"
check restore "$D/image.nii.gz" "$O/warped.nii.gz" "$O/restored_chain.nii.gz" "$D/image_interior.nii.gz"

# 3. det J of a quadratic field (central differences are exact) against the analytic one.
"$BIN/reg-jacobian" $Q "$D/quadratic_field.nii.gz" -o "$O/detj.nii.gz" --mask "$D/quadratic_interior.nii.gz" \
  --report "$O/detj.json" >"$O/detj.txt"
grep -q "folded (det J <= 0) 0%" "$O/detj.txt" || fail "reg-jacobian summary: $(cat "$O/detj.txt")"
check detj "$O/detj.nii.gz" "$D/quadratic_detj.nii.gz" "$D/quadratic_interior.nii.gz" "$O/detj.json"

# 4. A whole-voxel translation with nearest interpolation is exact (voxels 1 x 1 x 2.5 mm).
printf '1 0 0 2\n0 1 0 -1\n0 0 1 0\n0 0 0 1\n' >"$O/shift.txt"
"$BIN/reg-warp" $Q "$D/image.nii.gz" -t "$O/shift.txt" --interpolation nearest -o "$O/shifted.nii.gz"
check shift "$D/image.nii.gz" "$O/shifted.nii.gz"

# 5. Metrics of known shapes: spheres shifted by 2 mm, landmarks moved by 1, 2, 3 mm, skin plane.
"$BIN/reg-eval" $Q --labels-estimated "$D/labels_estimated.nii.gz" --labels-true "$D/labels_true.nii.gz" \
  --landmarks-estimated "$D/landmarks_moved.csv" --landmarks-true "$D/landmarks.csv" \
  --skin-mesh "$D/skin_plane.off" --tumour-label 6 --report "$O/eval.json" >"$O/eval.txt"
grep -q "skin-projection distance" "$O/eval.txt" || fail "reg-eval table: $(cat "$O/eval.txt")"
check eval "$O/eval.json"

# 6. Landmarks: csv -> fcsv -> csv, warped by an affine and back with --invert.
"$BIN/reg-convert" $Q "$D/landmarks.csv" -o "$O/landmarks.fcsv"
"$BIN/reg-convert" $Q "$O/landmarks.fcsv" -o "$O/landmarks_back.csv"
check points_equal "$D/landmarks.csv" "$O/landmarks_back.csv" 0 0 0
"$BIN/reg-warp" $Q "$D/landmarks.csv" -t "$D/translate.txt" -o "$O/landmarks_moved.csv"
check points_equal "$D/landmarks.csv" "$O/landmarks_moved.csv" 1.5 -2 0.5
"$BIN/reg-warp" $Q "$O/landmarks_moved.csv" -t "$D/translate.txt" --invert -o "$O/landmarks_restored.csv"
check points_equal "$D/landmarks.csv" "$O/landmarks_restored.csv" 0 0 0

# 7. Affines compose into an affine; a mesh warps and converts.
"$BIN/reg-compose" $Q "$D/translate.txt" "$D/translate.txt" -o "$O/twice.txt"
check affine "$O/twice.txt"
"$BIN/reg-warp" $Q "$D/tet_surface.off" -t "$D/translate.txt" -o "$O/tet_moved.ply"
"$BIN/reg-info" "$O/tet_moved.ply" --report "$O/tet_moved.json" >/dev/null
"$PY" -c "import json,sys; r=json.load(open(sys.argv[1])); assert abs(r['signed_volume_mm3']-1000/6)<1e-9 and abs(r['bounds_min_mm'][0]-1.5)<1e-12, r" "$O/tet_moved.json"
# 8. Tet meshes: .msh -> .vtu -> .msh keeps volume and regions; a warp moves the nodes.
"$BIN/reg-convert" $Q "$D/cube.msh" -o "$O/cube.vtu"
"$BIN/reg-convert" $Q "$O/cube.vtu" -o "$O/cube_back.msh"
"$BIN/reg-warp" $Q "$O/cube.vtu" -t "$D/translate.txt" -o "$O/cube_moved.vtu"
for f in "$D/cube.msh" "$O/cube.vtu" "$O/cube_back.msh" "$O/cube_moved.vtu"; do
  "$BIN/reg-info" "$f" --report "$O/tet.json" >/dev/null
  "$PY" -c "import json,sys; r=json.load(open(sys.argv[1])); assert r['kind']=='tet_mesh' and r['tets']==5 and abs(r['volume_mm3']-1000)<1e-9 and r['inverted_or_degenerate']==0 and r['regions']=={'1':3,'2':2}, r" "$O/tet.json"
done
# Triangle surfaces in .vtu: off -> vtu -> warp -> ply.
"$BIN/reg-convert" $Q "$D/tet_surface.off" -o "$O/surface.vtu"
"$BIN/reg-warp" $Q "$O/surface.vtu" -t "$D/translate.txt" -o "$O/surface_moved.vtu"
"$BIN/reg-convert" $Q "$O/surface_moved.vtu" -o "$O/surface_moved.ply"
"$BIN/reg-info" "$O/surface_moved.ply" --report "$O/surface_moved.json" >/dev/null
"$PY" -c "import json,sys; r=json.load(open(sys.argv[1])); assert abs(r['signed_volume_mm3']-1000/6)<1e-9 and abs(r['bounds_min_mm'][1]+2)<1e-12, r" "$O/surface_moved.json"
for f in image.nii.gz field.nii.gz landmarks.csv translate.txt tet_surface.off; do
  "$BIN/reg-info" "$D/$f" --report "$O/info.json" >/dev/null
done
"$BIN/reg-convert" $Q "$D/field.nii.gz" -o "$O/field.h5"
"$BIN/reg-convert" $Q "$O/field.h5" -o "$O/field_back.nii.gz"
"$PY" -W ignore -c "
import sys, numpy as np, nibabel as nib
a, b = nib.load(sys.argv[1]), nib.load(sys.argv[2])
assert b.shape == a.shape and int(b.header['intent_code']) == 1006
assert np.array_equal(np.asarray(a.dataobj), np.asarray(b.dataobj)) and np.allclose(a.affine, b.affine)
" "$D/field.nii.gz" "$O/field_back.nii.gz"
echo "tools_roundtrip: all checks passed"
