#!/usr/bin/env bash
# gt-dvf.sh — surface-driven ground-truth DVF of one case (seed 001 ch. 7.3, issue 8), chaining
# the regfem tools, written as one atomic HDF5 record (reg-record):
#
#   prone volume (mask or closed mesh), prone skin, supine surface, landmarks
#   1. rigid alignment on the sternal landmarks (reg-affine, Umeyama): supine → prone frame
#   2. learning grid N³ over the prone volume and the aligned supine surface: SDF_P (reg-sdf),
#      mask_p (reg-voxelize), DF_I (reg-sdf --unsigned); the tumour must lie inside the volume
#   3. breast-axis fiducials in both positions (reg-fiducials; supine cranial/caudal axes along the geodesic)
#   4. Laplacian surface deformation of the prone skin onto the fiducials (reg-laplace), each fiducial
#      constrained where it lies inside its face (barycentric)
#   5. non-rigid ICP onto the supine surface → dense correspondences (reg-nicp), the fiducials' faces pinned
#   6. landmark LDDMM (reg-lddmm): surface correspondences + nipple + tumour with heavier
#      weights (+ optional fixed chest-wall points, + optional mask term) → U_GT on the grid,
#      zero outside the prone volume. Tolerance loop (seed Fig. 7.6): the LDDMM settings are
#      tightened attempt by attempt until tumour and nipple land within the tolerances; every
#      attempt is recorded; a case that cannot meet them is recorded with achieved_met = 0
#      (and the script exits 3 unless --accept-unmet).
#   7. reg-record → RECORD.h5 (sdf_p, df_i, u_gt, mask_p, attributes).
#
# Usage:
#   gt-dvf.sh --case NAME --prone-volume MASK.nii.gz|VOLUME.ply --prone-skin SKIN.ply
#             --supine-surface SUPINE.ply --prone-landmarks P.csv --supine-landmarks S.csv -o RECORD.h5
#             [--supine-mask MASK.nii.gz --image-weight W] [--fixed-surface CHEST.ply]
#             [--grid 64] [--margin 10] [--tumour-tolerance 1] [--nipple-tolerance 2]
#             [--sternal "sternoclavicular_left sternoclavicular_right lower_sternum"]
#             [--every K] [--samples K] [--max-attempts N] [--accept-unmet] [--work DIR]
#             [--attribute KEY=VALUE]... [--threads N]
#             [--arap N] [--sigma-scale F] [--fixed-weight W] [--nicp-landmark-weight W] [--nicp-stiffness "A B ..."]
#             [--max-edge MM] [--laplace-max-edge MM] [--face-points|--vertex-points] [--supine-geodesic-axes "AXIS ..."]
#   --max-edge MM: refine the prone skin first (reg-remesh, longest-edge bisection; shape unchanged) so that
#     no edge is longer than MM, for every later step (default 0: use the skin as given);
#   --laplace-max-edge MM: the Laplacian step alone solves on such a refined copy (reg-laplace --max-edge);
#   --face-points (default): the Laplacian constrains each fiducial inside its face (reg-laplace --face-points);
#     --vertex-points: at its nearest vertex (session 3; refuses fiducials far from every vertex);
#   --supine-geodesic-axes "AXIS ...": the supine fiducials of these axes follow the geodesic
#     (reg-fiducials --curve geodesic) instead of the plane section (default "cranial caudal"; "" for none);
#   --samples K: fiducials per axis (default 6).
#   --arap N: as-rigid-as-possible iterations of the Laplacian step (cap; default 30, stops earlier once an
#     iteration moves the skin < 0.05 mm RMS; 0: linear Laplacian);
#   --sigma-scale F: multiplies every attempt's LDDMM kernel widths (default 1: 30 + 15 mm first);
#   --fixed-weight W: LDDMM weight of each chest-wall point (--fixed-surface; default 1).
# Landmark CSVs (name,x,y,z mm RAS+) need, on BOTH sides: nipple, tumour, base_medial,
# base_lateral, base_cranial, base_caudal and the sternal landmarks.
# Exit status: 0 record written (tolerance met, or --accept-unmet), 3 record written but
# tolerance not met, 1 bad input or a failing tool (no record).
# Tools from $REGFEM_BIN (default build/bin beside this script) or PATH.

# shellcheck source=lib/common.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/common.bash" gt-dvf

case_name="" prone_volume="" prone_skin="" supine="" lm_p="" lm_s="" output="" supine_mask="" fixed_surface=""
grid=64 margin=10 tol_t=1.0 tol_n=2.0 sternal="sternoclavicular_left sternoclavicular_right lower_sternum"
every=12 samples=6 max_attempts=4 accept_unmet=0 work="" threads=1 image_weight=1 sigma_scale=1
nicp_landmark_weight=10 nicp_stiffness="" arap=30 fixed_weight=1 max_edge=0 laplace_max_edge=0 face_points=1 supine_geodesic_axes="cranial caudal"
attributes=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --case) case_name="$2"; shift 2 ;;
    --prone-volume) prone_volume="$2"; shift 2 ;;
    --prone-skin) prone_skin="$2"; shift 2 ;;
    --supine-surface) supine="$2"; shift 2 ;;
    --prone-landmarks) lm_p="$2"; shift 2 ;;
    --supine-landmarks) lm_s="$2"; shift 2 ;;
    --supine-mask) supine_mask="$2"; shift 2 ;;
    --image-weight) image_weight="$2"; shift 2 ;;
    --fixed-surface) fixed_surface="$2"; shift 2 ;;
    -o|--output) output="$2"; shift 2 ;;
    --grid) grid="$2"; shift 2 ;;
    --margin) margin="$2"; shift 2 ;;
    --tumour-tolerance) tol_t="$2"; shift 2 ;;
    --nipple-tolerance) tol_n="$2"; shift 2 ;;
    --sternal) sternal="$2"; shift 2 ;;
    --every) every="$2"; shift 2 ;;
    --samples) samples="$2"; shift 2 ;;
    --sigma-scale) sigma_scale="$2"; shift 2 ;;
    --nicp-landmark-weight) nicp_landmark_weight="$2"; shift 2 ;;
    --nicp-stiffness) nicp_stiffness="$2"; shift 2 ;;
    --arap) arap="$2"; shift 2 ;;
    --fixed-weight) fixed_weight="$2"; shift 2 ;;
    --max-edge) max_edge="$2"; shift 2 ;;
    --laplace-max-edge) laplace_max_edge="$2"; shift 2 ;;
    --face-points) face_points=1; shift ;;
    --vertex-points) face_points=0; shift ;;
    --supine-geodesic-axes) supine_geodesic_axes="$2"; shift 2 ;;
    --max-attempts) max_attempts="$2"; shift 2 ;;
    --accept-unmet) accept_unmet=1; shift ;;
    --work) work="$2"; shift 2 ;;
    --attribute) attributes+=(--attribute "$2"); shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) die "unknown option $1 (see --help)" ;;
  esac
done
[[ -n "$case_name" && -n "$prone_volume" && -n "$prone_skin" && -n "$supine" && -n "$lm_p" && -n "$lm_s" && -n "$output" ]] ||
  die "--case, --prone-volume, --prone-skin, --supine-surface, --prone-landmarks, --supine-landmarks and -o are required"
for f in "$prone_volume" "$prone_skin" "$supine" "$lm_p" "$lm_s" ${supine_mask:+"$supine_mask"} ${fixed_surface:+"$fixed_surface"}; do
  [[ -f "$f" ]] || die "$f: no such file"
done
abs() { echo "$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"; }
prone_volume=$(abs "$prone_volume"); prone_skin=$(abs "$prone_skin"); supine=$(abs "$supine")
lm_p=$(abs "$lm_p"); lm_s=$(abs "$lm_s")
[[ -n "$supine_mask" ]] && supine_mask=$(abs "$supine_mask")
[[ -n "$fixed_surface" ]] && fixed_surface=$(abs "$fixed_surface")
mkdir -p "$(dirname "$output")"; output=$(abs "$output")
if [[ -z "$work" ]]; then work=$(mktemp -d "${TMPDIR:-/tmp}/gt-dvf.XXXXXX"); trap 'rm -rf "$work"' EXIT; fi
mkdir -p "$work"; cd "$work"
Q=(--quiet --threads "$threads")
t_start=$SECONDS
log() { echo "gt-dvf[$case_name]: $*" >&2; }

# 0. Landmarks present on both sides (a landmark missing from one side is a clear error).
"$PY" "$here/dvf_tools.py" check-landmarks "$lm_p" "$lm_s" nipple tumour base_medial base_lateral base_cranial base_caudal $sternal

# 1. Rigid alignment on the sternal landmarks. reg-affine's T maps fixed to moving points:
#    fixed = supine, moving = prone carries supine points into the prone frame (points are
#    pushed); the swapped fit pulls the supine mask back onto prone-frame grids.
# shellcheck disable=SC2086
"$PY" "$here/dvf_tools.py" pick "$lm_p" sternal_p.csv $sternal
# shellcheck disable=SC2086
"$PY" "$here/dvf_tools.py" pick "$lm_s" sternal_s.csv $sternal
case "$prone_volume" in
  *.nii|*.nii.gz) anyimg="$prone_volume" ;;
  *) T reg-sdf "${Q[@]}" "$prone_volume" --grid 8 -o anyimg.nii.gz; anyimg=anyimg.nii.gz ;;
esac
T reg-affine "${Q[@]}" --fixed "$anyimg" --moving "$anyimg" --landmarks-fixed sternal_s.csv --landmarks-moving sternal_p.csv \
  --landmark-model rigid --landmarks-only --output-transform rigid_s2p.txt --report rigid.json
T reg-affine "${Q[@]}" --fixed "$anyimg" --moving "$anyimg" --landmarks-fixed sternal_p.csv --landmarks-moving sternal_s.csv \
  --landmark-model rigid --landmarks-only --output-transform rigid_p2s.txt
T reg-warp "${Q[@]}" "$supine" -t rigid_s2p.txt -o supine_aligned.ply
T reg-warp "${Q[@]}" "$lm_s" -t rigid_s2p.txt -o lm_s_aligned.csv

# 2. Learning grid and distance fields.
case "$prone_volume" in
  *.nii|*.nii.gz) T reg-surface "${Q[@]}" "$prone_volume" --smooth 10 -o prone_volume.ply ;;
  *) cp "$prone_volume" prone_volume.ply ;;
esac
T reg-sdf "${Q[@]}" prone_volume.ply --grid "$grid" --margin "$margin" --with supine_aligned.ply -o sdf_p.nii.gz
T reg-voxelize "${Q[@]}" prone_volume.ply --reference sdf_p.nii.gz -o mask_p.nii.gz
T reg-sdf "${Q[@]}" supine_aligned.ply --unsigned --reference sdf_p.nii.gz -o df_i.nii.gz
"$PY" "$here/dvf_tools.py" check-inside sdf_p.nii.gz "$lm_p" tumour
"$PY" "$here/dvf_tools.py" check-inside sdf_p.nii.gz "$lm_p" nipple 2>/dev/null ||
  "$PY" - "$lm_p" <<'PY' || die "$lm_p: nipple is farther than 5 mm from the prone volume"
import sys, csv, nibabel as nib, numpy as np
sys.path.insert(0, "."); lm = {r[0]: np.array(list(map(float, r[1:4]))) for r in csv.reader(open(sys.argv[1])) if r and r[0] != "name"}
img = nib.load("sdf_p.nii.gz"); ijk = np.rint(np.linalg.solve(img.affine, np.append(lm["nipple"], 1))[:3]).astype(int)
ok = np.all(ijk >= 0) and np.all(ijk < img.shape[:3]) and float(np.asarray(img.dataobj)[tuple(ijk)]) < 5
sys.exit(0 if ok else 1)
PY
supine_mask_args=()
if [[ -n "$supine_mask" ]]; then
  T reg-warp "${Q[@]}" "$supine_mask" -t rigid_p2s.txt -r sdf_p.nii.gz --interpolation nearest -o mask_s.nii.gz
  supine_mask_args=(--source-mask mask_p.nii.gz --target-mask mask_s.nii.gz --image-weight "$image_weight")
fi

# 3. Fiducials along the breast axes, prone and (aligned) supine. The prone skin is refined first
#    (long sliver faces on steep walls would put fiducials far from every vertex and leave the
#    Laplacian/ARAP discretisation coarse where the breast swings); the refined skin is the
#    surface of steps 3-5.
if awk -v e="$max_edge" 'BEGIN { exit !(e > 0) }'; then
  T reg-remesh "${Q[@]}" "$prone_skin" --max-edge "$max_edge" -o prone_skin_fine.ply --report remesh.json
  prone_skin="$work/prone_skin_fine.ply"
fi
"$PY" "$here/dvf_tools.py" pick "$lm_p" fid_in_p.csv nipple base_medial base_lateral base_cranial base_caudal
"$PY" "$here/dvf_tools.py" pick lm_s_aligned.csv fid_in_s.csv nipple base_medial base_lateral base_cranial base_caudal
T reg-fiducials "${Q[@]}" "$prone_skin" --landmarks fid_in_p.csv --samples "$samples" -o fid_p.csv
T reg-fiducials "${Q[@]}" supine_aligned.ply --landmarks fid_in_s.csv --samples "$samples" -o fid_s.csv
# The breast falls laterally when supine: on the axes across the fall (cranial, caudal) the plane
# through the moved nipple cuts the skin off the material line, and the geodesic stays closer to it
# (measured against the FE truth on ten cases, docs/fiducials.md); on medial/lateral the plane is better.
if [[ -n "$supine_geodesic_axes" ]]; then
  T reg-fiducials "${Q[@]}" supine_aligned.ply --landmarks fid_in_s.csv --samples "$samples" --curve geodesic -o fid_s_geodesic.csv
  # shellcheck disable=SC2086
  "$PY" - fid_s.csv fid_s_geodesic.csv $supine_geodesic_axes <<'PY'
import sys
plane, geo, axes = sys.argv[1], sys.argv[2], set(sys.argv[3:])
g = {l.split(",")[0]: l for l in open(geo)}
rows = [g[l.split(",")[0]] if l.split(",")[0].rsplit("_", 1)[0] in axes else l for l in open(plane)]
open(plane, "w").writelines(rows)
PY
fi

# 4-5. Laplacian deformation (boundary loops fixed) and non-rigid ICP. NICP's source is the
#      Laplacian result, whose control vertices already sit on the supine fiducials: they are
#      pinned there (source = target = fid_s; prone positions would snap to wrong vertices).
T reg-laplace "${Q[@]}" "$prone_skin" --source-landmarks fid_p.csv --target-landmarks fid_s.csv --fixed-boundary --arap "$arap" --arap-tolerance 0.05 \
  --max-edge "$laplace_max_edge" $([[ $face_points -eq 1 ]] && echo --face-points) \
  --output-constrained pins.csv -o laplace.ply --report laplace.json
# With --face-points a fiducial lies inside a face: NICP pins that face's vertices where the Laplacian put them.
pins=fid_s.csv; [[ $face_points -eq 1 ]] && pins=pins.csv
T reg-nicp "${Q[@]}" --source laplace.ply --target supine_aligned.ply -o nicp.ply --reference-surface "$prone_skin" \
  --source-landmarks "$pins" --target-landmarks "$pins" --landmark-weight "$nicp_landmark_weight" ${nicp_stiffness:+--stiffness $nicp_stiffness} --output-source-points surf_p.csv \
  --output-target-points surf_s.csv --every "$every" --report nicp.json

# 6. LDDMM landmarks: surface correspondences + nipple + tumour (+ fixed chest-wall points).
"$PY" - "$lm_p" lm_s_aligned.csv "$fixed_surface" <<'PY'
import csv, sys
def rd(p): return [r for r in csv.reader(open(p)) if r and r[0] != "name"]
sp, ss = rd("surf_p.csv"), rd("surf_s.csv")
lp = {r[0]: r for r in rd(sys.argv[1])}; ls = {r[0]: r for r in rd(sys.argv[2])}
with open("src.csv", "w") as a, open("dst.csv", "w") as b:
    a.write("name,x,y,z\n"); b.write("name,x,y,z\n")
    for r in sp: a.write(",".join(["s_" + r[0]] + r[1:4]) + "\n")
    for r in ss: b.write(",".join(["s_" + r[0]] + r[1:4]) + "\n")
    for n in ("nipple", "tumour"):
        a.write(",".join([n] + lp[n][1:4]) + "\n"); b.write(",".join([n] + ls[n][1:4]) + "\n")
PY
if [[ -n "$fixed_surface" ]]; then
  "$PY" "$here/dvf_tools.py" mesh-points "$fixed_surface" fixed.csv --prefix fixed --every "$((every * 3))"
  tail -n +2 fixed.csv >> src.csv; tail -n +2 fixed.csv >> dst.csv
fi
n_landmarks=$(($(wc -l < src.csv) - 1))

# Tolerance loop (seed Fig. 7.6): attempt k uses the k-th settings row.
#   weight of nipple/tumour | kernel sigmas (mm) | L-BFGS cap | time steps | control points
attempt_settings=(
  "100|30 15|60|6|landmarks"
  "300|30 15|120|8|landmarks"
  "1000|22.5 10.5|200|10|landmarks"
  "3000|18 9|300|12|landmarks"
)
met=0 k=0
echo "[]" > attempts.json
for row in "${attempt_settings[@]}"; do
  k=$((k + 1)); [[ $k -le $max_attempts ]] || break
  IFS='|' read -r w sig iters steps control <<< "$row"
  sig=$(awk -v f="$sigma_scale" '{ for (i = 1; i <= NF; ++i) printf "%s%g", (i > 1 ? " " : ""), $i * f }' <<< "$sig")
  printf 'name,weight\nnipple,%s\ntumour,%s\n' "$w" "$w" > weights.csv
  [[ -f fixed.csv ]] && tail -n +2 fixed.csv | cut -d, -f1 | sed "s/\$/,$fixed_weight/" >> weights.csv
  t0=$SECONDS
  # shellcheck disable=SC2086
  T reg-lddmm "${Q[@]}" --reference sdf_p.nii.gz --source-landmarks src.csv --target-landmarks dst.csv --weights weights.csv \
    --sigma $sig --time-steps "$steps" --iterations "$iters" --control-points "$control" "${supine_mask_args[@]}" --allow-outside \
    --output-forward "u_full_$k.nii.gz" --output-detj "detj_$k.nii.gz" --report "lddmm_$k.json"
  # Zero outside the prone volume after the flow (det J of the map itself, inside the volume).
  jrange=$("$PY" "$here/dvf_tools.py" zero-outside "u_full_$k.nii.gz" mask_p.nii.gz "u_gt_$k.nii.gz" --detj "detj_$k.nii.gz")
  verdict=$("$PY" - "$k" "$w" "$sig" "$iters" "$steps" "$control" "$((SECONDS - t0))" "$tol_t" "$tol_n" $jrange <<'PY'
import json, sys
k, w, sig, iters, steps, control, secs, tt, tn, jmin, jmax = sys.argv[1:]
r = json.load(open(f"lddmm_{k}.json"))
lm = r["landmarks"]
a = {"attempt": int(k), "nipple_tumour_weight": float(w), "sigma_mm": [float(s) for s in sig.split()],
     "iterations_cap": int(iters), "time_steps": int(steps), "control_points": control, "seconds": int(secs),
     "tumour_mm": lm["tumour"]["error_mm"], "nipple_mm": lm["nipple"]["error_mm"],
     "mean_landmark_mm": r["lddmm"]["residual"], "max_landmark_mm": r["lddmm"]["details"]["max_error_mm"],
     "min_detj": float(jmin), "max_detj": float(jmax), "min_detj_grid": r["det_jacobian"]["min"],
     "lddmm_converged": r["lddmm"]["converged"], "evaluations": r["lddmm"]["iterations"]}
a["met"] = a["tumour_mm"] <= float(tt) and a["nipple_mm"] <= float(tn) and a["min_detj"] > 0
hist = json.load(open("attempts.json")); hist.append(a); json.dump(hist, open("attempts.json", "w"), indent=1)
print("met" if a["met"] else "unmet", "%.3f %.3f %.3f" % (a["tumour_mm"], a["nipple_mm"], a["min_detj"]))
PY
)
  log "attempt $k (w=$w, sigma=$sig, cap $iters, $steps steps, $control): tumour/nipple/minJ = ${verdict#* }"
  if [[ "$verdict" == met* ]]; then met=1; break; fi
done
# CPU seconds of the tools so far (user + system of the children), for throughput figures.
tmp_times=times.txt; times > "$tmp_times"; cpu=$(tail -1 "$tmp_times" | awk '{ s = 0; for (i = 1; i <= 2; ++i) { split($i, a, "m"); s += a[1] * 60 + a[2] } printf "%.2f", s }')
"$PY" - "$tol_t" "$tol_n" "$met" "$n_landmarks" "$cpu" "$((SECONDS - t_start))" <<'PY'
import json, sys
tt, tn, met, n = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
cpu, wall = float(sys.argv[5]), float(sys.argv[6])
hist = json.load(open("attempts.json"))
best = hist[-1] if met else min(hist, key=lambda a: max(a["tumour_mm"] / tt, a["nipple_mm"] / tn) + (1e9 if a["min_detj"] <= 0 else 0))
rig = json.load(open("rigid.json"))
nicp = json.load(open("nicp.json"))
out = {"achieved": {"tumour_mm": best["tumour_mm"], "nipple_mm": best["nipple_mm"], "min_detj": best["min_detj"],
                    "met": bool(met), "attempts": len(hist), "chosen_attempt": best["attempt"],
                    "tumour_tolerance_mm": tt, "nipple_tolerance_mm": tn, "lddmm_landmarks": n,
                    "cpu_seconds": cpu, "wall_seconds": wall},
       "attempts": hist, "rigid": rig, "nicp": nicp}
json.dump(out, open("achieved.json", "w"), indent=1)
json.dump(hist, open("attempts_compact.json", "w"), separators=(",", ":"))
PY
chosen=$("$PY" -c "import json;print(json.load(open('achieved.json'))['achieved']['chosen_attempt'])")
cp "u_gt_$chosen.nii.gz" u_gt.nii.gz; cp "detj_$chosen.nii.gz" detj.nii.gz; cp "u_full_$chosen.nii.gz" u_full.nii.gz

# 7. The record (atomic).
T reg-record --quiet --case "$case_name" --sdf-p sdf_p.nii.gz --df-i df_i.nii.gz --u-gt u_gt.nii.gz --mask-p mask_p.nii.gz \
  --landmarks-prone "$lm_p" --landmarks-supine lm_s_aligned.csv --achieved achieved.json \
  --attribute "tolerance_attempts=$(cat attempts_compact.json)" --attribute "rigid_supine_to_prone=$(tr '\n' ' ' < rigid_s2p.txt)" \
  --attribute "pipeline=gt-dvf.sh" --attribute "grid=$grid" "${attributes[@]}" -o "$output"
log "record $output ($((SECONDS - t_start)) s, tolerance $([[ $met -eq 1 ]] && echo met || echo NOT met))"
if [[ $met -eq 0 && $accept_unmet -eq 0 ]]; then
  echo "gt-dvf[$case_name]: tolerance not met (tumour <= $tol_t mm, nipple <= $tol_n mm) after $k attempts; recorded with achieved_met=0" >&2
  exit 3
fi
