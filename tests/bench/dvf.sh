#!/usr/bin/env bash
# Throughput of the ground-truth DVF generation (issue 8): FE synthesis (fe_synth.sh case:
# fem-solve + fem-warp + pushing skin and landmarks) and the surface-driven pipeline
# (gt-dvf.sh at 64³) per case, wall and CPU seconds side by side, with the accuracy against the
# FE field. No peer tool generates these records; the seed (001 ch. 7) gives no timing.
#   tests/bench/dvf.sh [BIN_DIR] [WORK_DIR] [CASES]      (defaults build/bin, /tmp/dvf-bench, 3)
# Throughput on 2 cores is quoted as 2 × 60 / (CPU seconds per case): the batch runs one
# single-threaded case per core (snakemake -j 2). The machine is shared: the load is printed.
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bin="${1:-$src/build/bin}"; work="${2:-/tmp/dvf-bench}"; n="${3:-3}"
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
export REGFEM_BIN="$bin"
mkdir -p "$work"; cd "$work"
echo "load: $(uptime)"
timed() {  # timed LABEL CMD... → appends "LABEL wall user sys" to times.txt
  local label="$1"; shift
  /usr/bin/time -f "$label %e %U %S" -a -o times.txt "$@"
}
rm -f times.txt
[[ -d geometry ]] || timed geometry bash "$src/pipelines/fe_synth.sh" geometry geometry
bash "$src/pipelines/fe_synth.sh" sweep-list "$n" 5 > sweep.tsv
tail -n +2 sweep.tsv | while IFS=$'\t' read -r name mu skin tilt boundary slide; do
  rm -rf "synth/$name" "work/$name" "records/$name.h5"
  timed "fe_$name" bash "$src/pipelines/fe_synth.sh" case geometry "synth/$name" "$mu" "$skin" "$tilt" "$boundary" "$slide"
  timed "gt_$name" bash "$src/pipelines/gt-dvf.sh" --case "$name" --prone-volume geometry/prone_mask.nii.gz \
    --prone-skin geometry/skin_open.ply --supine-surface "synth/$name/supine_skin.ply" \
    --prone-landmarks geometry/landmarks.csv --supine-landmarks "synth/$name/supine_landmarks.csv" \
    --fixed-surface geometry/phantom/chest_wall.ply --grid 64 --threads 1 --accept-unmet --work "work/$name" \
    -o "records/$name.h5" 2>/dev/null
  "$PY" "$src/pipelines/dvf_tools.py" validate --u-gt "work/$name/u_gt.nii.gz" --u-ref "synth/$name/u_prone.nii.gz" \
    --mask "work/$name/mask_p.nii.gz" --u-full "work/$name/u_full.nii.gz" --detj "work/$name/detj.nii.gz" \
    --lm-prone geometry/landmarks.csv --lm-supine "work/$name/lm_s_aligned.csv" --attempts "work/$name/achieved.json" \
    --surface-pairs "work/$name/surf_p.csv" "work/$name/surf_s.csv" \
    --params "synth/$name/case.json" -o "validation_$name.json"
done
"$PY" - <<'PY'
import glob, json, statistics as st
t = {}
for line in open("times.txt"):
    f = line.split()
    if len(f) == 4 and f[0][0].isalpha():
        t[f[0]] = (float(f[1]), float(f[2]) + float(f[3]))
print("| case | FE synthesis wall / CPU (s) | gt-dvf 64³ wall / CPU (s) | tumour (mm) | nipple (mm) | mean err in volume (mm) | min det J |")
print("| --- | --- | --- | --- | --- | --- | --- |")
fe, gt = [], []
for v in sorted(glob.glob("validation_*.json")):
    c = v[len("validation_"):-5]; d = json.load(open(v)); a = d.get("achieved", {})
    fw, fc = t.get("fe_" + c, (float("nan"),) * 2); gw, gc = t.get("gt_" + c, (float("nan"),) * 2)
    fe.append(fc); gt.append(gc)
    print(f"| {c} | {fw:.1f} / {fc:.1f} | {gw:.1f} / {gc:.1f} | {a.get('tumour_mm', float('nan')):.2f} | "
          f"{a.get('nipple_mm', float('nan')):.2f} | {d['mean_error_mm']:.2f} | {d.get('min_detj', float('nan')):.3f} |")
if gt:
    print(f"median CPU per case: gt-dvf {st.median(gt):.1f} s -> {120 / st.median(gt):.2f} cases/min on 2 cores "
          f"(goal >= 1); FE synthesis {st.median(fe):.1f} s -> {120 / st.median(fe):.2f} cases/min")
PY
echo "load: $(uptime)"
