#!/usr/bin/env bash
# pipelines/fe_synth.sh on a coarse phantom (4 x 4 x 6 mm voxels, 18 mm cells; seconds): the
# geometry, one FE case (outputs whole, the solver's min det F in its report), the truth gate
# (a case whose smallest element volume ratio is below REGFEM_MIN_ELEMENT_J is refused in one
# line and leaves no case folder), bad parameters, and a resumable sweep that reports a failed
# row and goes on.
set -euo pipefail
python3() { "${REGFEM_PYTHON:-/usr/bin/python3}" "$@"; }
bin="$1"; scratch="$2"; src="$3"
rm -rf "$scratch"; mkdir -p "$scratch"; cd "$scratch"
if ! python3 -c "import nibabel, numpy, scipy" 2>/dev/null; then echo "skip: python3-nibabel/scipy missing"; exit 0; fi
export REGFEM_BIN="$bin"
synth=(bash "$src/pipelines/fe_synth.sh")
"${synth[@]}" geometry g --voxel "4 4 6" 2> geometry.log || { cat geometry.log; exit 1; }
# 1. One FE case.
"${synth[@]}" case g c1 300 5 0 fixed 0 2> c1.log || { cat c1.log; exit 1; }
for f in case.json fem_solve.json u.vtu u_prone.nii.gz supine_skin.ply supine_landmarks.csv supine_mask.nii.gz; do
  [[ -s "c1/$f" ]] || { echo "c1/$f missing"; exit 1; }
done
python3 - <<'PY'
import json
j = json.load(open("c1/fem_solve.json"))["details"]["min_element_j"]
assert 0.1 < j < 1.5, j
print("min det F", j)
PY
# 2. The truth gate: an impossible threshold refuses the same, converged, case.
if REGFEM_MIN_ELEMENT_J=100 "${synth[@]}" case g c2 300 5 0 fixed 0 2> c2.log; then echo "gate did not refuse"; exit 1; fi
tail -1 c2.log | grep -q "c2: the FE solution has a collapsed element (min det F .* < 100" || { cat c2.log; exit 1; }
[[ ! -e c2 && ! -e c2.tmp ]] || { echo "refused case left files"; exit 1; }
if REGFEM_MIN_ELEMENT_J=abc "${synth[@]}" case g c3 300 5 0 fixed 0 2> c3.log; then echo "bad threshold accepted"; exit 1; fi
grep -q "REGFEM_MIN_ELEMENT_J 'abc' is not a number" c3.log || { cat c3.log; exit 1; }
# 3. Bad parameters: one line, no case.
if "${synth[@]}" case g c4 soft 5 0 fixed 0 2> c4.log; then echo "bad mu accepted"; exit 1; fi
grep -q "mu_pa 'soft' is not a number" c4.log || { cat c4.log; exit 1; }
if "${synth[@]}" case g c5 300 5 0 glued 0 2> c5.log; then echo "bad boundary accepted"; exit 1; fi
[[ ! -e c4 && ! -e c5 ]] || { echo "bad case left a folder"; exit 1; }
# 4. A sweep: the broken row is reported, the good one made; the rerun skips what exists.
printf 'case\tmu_pa\tskin_ratio\ttilt_deg\tboundary\tslide_mm\nok\t250\t4\t5\tsliding\t3\nbroken\t250\t4\t5\tglued\t0\n' > sweep.tsv
if "${synth[@]}" sweep g sweep.tsv cases 2> sweep.log; then echo "sweep hid the failed row"; exit 1; fi
grep -q "broken FAILED" sweep.log && [[ -f cases/ok/case.json && ! -e cases/broken ]] || { cat sweep.log; exit 1; }
stamp=$(stat -c '%i %Y' cases/ok/case.json)
"${synth[@]}" sweep g sweep.tsv cases 2> sweep2.log || true
grep -q "ok done" sweep2.log && [[ "$(stat -c '%i %Y' cases/ok/case.json)" == "$stamp" ]] || { cat sweep2.log; exit 1; }
echo "fe_synth: ok"
