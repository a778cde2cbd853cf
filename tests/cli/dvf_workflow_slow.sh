#!/usr/bin/env bash
# The DVF Snakemake workflow (pipelines/dvf/Snakefile) with the local profile, -j 2, on 10
# known-warp phantom cases (coarse phantom, 24³ learning grid, so it stays short):
#  1. one case has a broken sweep row: it fails, is reported in summary.md, the others go on;
#  2. the run is killed (SIGKILL, the whole process group) once a few records exist;
#  3. the rerun (after --unlock, needed after a SIGKILL) redoes only what is missing: finished records are not rewritten (same inode and
#     mtime), every record is whole (h5py reads it), and all nine good cases are validated;
#  4. after fixing the row, a third run does that case only.
set -euo pipefail
python3() { "${REGFEM_PYTHON:-/usr/bin/python3}" "$@"; }
bin="$1"; scratch="$2"; src="$3"
rm -rf "$scratch"; mkdir -p "$scratch"; cd "$scratch"
if ! python3 -c "import h5py, nibabel, numpy, scipy, yaml" 2>/dev/null; then echo "skip: python3 modules missing"; exit 0; fi
command -v snakemake >/dev/null || { echo "skip: snakemake missing"; exit 0; }
export REGFEM_BIN="$bin"
snake=(snakemake -s "$src/pipelines/dvf/Snakefile" --directory "$scratch/run" --profile "$src/pipelines/dvf/profiles/local"
       -j 2 --config cases=10 source=knownwarp grid=24 "geometry_args=--voxel 4,4,6")
mkdir -p run
{ printf 'case\tmu_pa\tskin_ratio\ttilt_deg\tboundary\tslide_mm\n'
  for i in $(seq 1 10); do
    mu=$((100 + 30 * i)); [[ $i -eq 7 ]] && mu=broken
    printf 'case_%04d\t%s\t5\t0\tfixed\t0\n' "$i" "$mu"
  done; } > run/sweep.tsv
# 1-2. First run, killed once three records exist.
setsid "${snake[@]}" > run1.log 2>&1 &
pid=$!
for _ in $(seq 1 1800); do
  n=$(ls run/records 2>/dev/null | grep -c "h5$" || true)
  [[ $n -ge 3 ]] && break
  kill -0 "$pid" 2>/dev/null || break
  sleep 1
done
kill -KILL -- "-$pid" 2>/dev/null || true
wait "$pid" 2>/dev/null || true
records=$(find run/records -name '*.h5' | sort)
echo "killed with $(echo "$records" | grep -c h5) records"
[[ $(echo "$records" | grep -c h5) -ge 3 ]] || { tail -30 run1.log; exit 1; }
# A record can exist while Snakemake still marks its job incomplete: the kill fell between the
# record's atomic rename and Snakemake's bookkeeping. Snakemake redoes such a job, which is right
# (it cannot know the job had finished); only the records it counts as finished must stay.
# Its marker is .snakemake/incomplete/<urlsafe base64 of the output path> (Snakemake 7).
before=""
for f in $records; do
  id=$(printf '%s' "${f#run/}" | base64 -w0 | tr '+/' '-_')
  [[ -e "run/.snakemake/incomplete/$id" ]] && { echo "$f: its job was still marked incomplete"; continue; }
  before+="$f"$'\n'
done
[[ $(echo "$before" | grep -c h5) -ge 1 ]] || { echo "no finished record at the kill"; exit 1; }
declare -A stamp
for f in $before; do stamp[$f]=$(stat -c '%i %Y' "$f"); done
# 3. Rerun (after a hard kill Snakemake's lock stays: --unlock first, as its message says).
"${snake[@]}" --unlock > unlock.log 2>&1
if "${snake[@]}" > run2.log 2>&1; then echo "rerun should report the broken case"; exit 1; fi
for f in $before; do [[ "$(stat -c '%i %Y' "$f")" == "${stamp[$f]}" ]] || { echo "$f was redone"; exit 1; }; done
grep -q "case_0007 | FAILED" run/summary.md || { cat run/summary.md; exit 1; }
test "$(grep -c '| validated |' run/summary.md)" -eq 9 || { cat run/summary.md; exit 1; }
python3 - <<'PY'
import glob, h5py, json
recs = sorted(glob.glob("run/records/*.h5"))
assert len(recs) == 9, recs
for r in recs:
    with h5py.File(r) as f:
        (name,) = list(f.keys())
        g = f[name]
        assert g["u_gt"].shape == (3, 24, 24, 24) and g["sdf_p"].shape == (24, 24, 24)
        assert "achieved_met" in g.attrs
for v in glob.glob("run/validation/*.json"):
    d = json.load(open(v))
    assert d["min_detj"] > 0 and d["mean_error_mm"] < d["mean_error_identity_mm"], (v, d)
print("records whole, validated")
PY
# 4. Fix the row: only case_0007 is made.
sed -i 's/\tbroken\t/\t310\t/' run/sweep.tsv
touch -d '2000-01-01' run/sweep.tsv   # an edited sweep list must not invalidate the finished cases
"${snake[@]}" > run3.log 2>&1 || { tail -30 run3.log; exit 1; }
for f in $before; do [[ "$(stat -c '%i %Y' "$f")" == "${stamp[$f]}" ]] || { echo "$f was redone"; exit 1; }; done
test "$(grep -c '| validated |' run/summary.md)" -eq 10 || { cat run/summary.md; exit 1; }
grep -q "rule gt:" run3.log
test "$(grep -c 'wildcards: case=' run3.log)" -eq 3   # synth, gt, validate of case_0007
echo "dvf workflow: ok"
