#!/usr/bin/env bash
# reg-sdf, reg-voxelize, reg-surface end to end: mesh -> SDF (NIfTI + sidecar, HDF5 + attributes),
# mesh -> mask -> SDF and -> surface (closed, Euler 2), and bad inputs (one line, exit 1, no output).
#   sdf_tools.sh BIN_DIR SCRATCH_DIR SOURCE_DIR
set -euo pipefail
bin="$1"; work="$2"
rm -rf "$work"; mkdir -p "$work"; cd "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }
# Octahedron of radius 10 mm (outward, CCW) and an open half of it.
{
  printf 'v 10 0 0\nv -10 0 0\nv 0 10 0\nv 0 -10 0\nv 0 0 10\nv 0 0 -10\n'
  printf 'f 1 3 5\nf 3 2 5\nf 2 4 5\nf 4 1 5\nf 3 1 6\nf 2 3 6\nf 4 2 6\nf 1 4 6\n'
} > oct.obj
head -10 oct.obj > open.obj

"$bin/reg-sdf" --help | grep -q "Example" || fail "reg-sdf --help has no example"
"$bin/reg-sdf" oct.obj -o sdf.nii.gz --grid 24 --margin 4 --quiet --report sdf.json.report
[[ -s sdf.nii.gz && -s sdf.json ]] || fail "reg-sdf wrote no image or sidecar"
grep -q '"normalised": false' sdf.json || fail "sidecar lacks normalisation"
grep -q '"closed_cycle": true' sdf.json.report || fail "report lacks closed_cycle"
"$bin/reg-sdf" oct.obj -o we_a.nii --grid 20 --quiet
"$bin/reg-sdf" oct.obj -o we_b.nii --grid 20 --winding-everywhere --quiet
cmp -s we_a.nii we_b.nii || fail "--winding-everywhere changed the field (the propagated signs must be w's)"
"$bin/reg-sdf" oct.obj -o sdf.h5 --grid 16 --normalise --sign parity --quiet
[[ -s sdf.h5 ]] || fail "no HDF5 output"
"$bin/reg-sdf" open.obj -o open.nii.gz --unsigned --grid 16 --quiet
[[ -s open.nii.gz ]] || fail "unsigned field of an open surface missing"

# Bad inputs: one line on stderr, exit 1, nothing written.
expect_error() {
  local out="$1"; shift
  set +e; "$@" 2> err.txt; local rc=$?; set -e
  [[ $rc -eq 1 ]] || fail "expected exit 1 from: $* (got $rc)"
  [[ $(wc -l < err.txt) -eq 1 ]] || fail "expected one error line from: $*: $(cat err.txt)"
  [[ ! -e "$out" ]] || fail "partial output $out left by: $*"
}
expect_error bad1.nii.gz "$bin/reg-sdf" open.obj -o bad1.nii.gz --sign parity --grid 16 --quiet
expect_error bad2.nii.gz "$bin/reg-sdf" missing.obj -o bad2.nii.gz --quiet
expect_error bad3.nii.gz "$bin/reg-sdf" oct.obj -o bad3.nii.gz --reference sdf.nii.gz --grid 8 --quiet
printf 'v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n' > broken.obj
expect_error bad4.nii.gz "$bin/reg-sdf" broken.obj -o bad4.nii.gz --quiet

# Mesh -> mask -> SDF and surface.
"$bin/reg-voxelize" oct.obj -o mask.nii.gz --reference sdf.nii.gz --quiet
"$bin/reg-sdf" mask.nii.gz -o mask_sdf.nii.gz --quiet
"$bin/reg-surface" mask.nii.gz -o surf.ply --smooth 5 --quiet --report surf.json
grep -q '"closed_manifold": true' surf.json || fail "surface not closed"
grep -q '"euler_characteristic": 2' surf.json || fail "surface Euler characteristic is not 2"
"$bin/reg-surface" mask_sdf.nii.gz -o surf_sdf.obj --iso 0 --quiet
[[ -s surf_sdf.obj ]] || fail "no iso-surface of the SDF"
# An empty mask (the mesh lies far outside the grid): clear errors from reg-sdf and reg-surface.
sed 's/^v \([^ ]*\) /v 500 /' oct.obj > far.obj
"$bin/reg-voxelize" far.obj -o empty.nii.gz --reference sdf.nii.gz --quiet
[[ -s empty.nii.gz ]] || fail "no empty mask written"
expect_error bad5.nii.gz "$bin/reg-sdf" empty.nii.gz -o bad5.nii.gz --quiet
expect_error bad6.ply "$bin/reg-surface" empty.nii.gz -o bad6.ply --quiet
echo "sdf_tools: ok"
