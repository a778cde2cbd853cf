#!/usr/bin/env bash
# The prone→supine MRI-to-MRI experiment of seed 000 (Babarenda Gamage et al.) on phantom
# volunteers with known truth, chained from regfem's tools:
#   1. phantom volunteer (prone MRI, labels, skin, landmarks)            reg-phantom
#   2. "acquired" supine MRI: FE on a FINER truth mesh at hidden θ_true, plus an extra
#      cranio-caudal ramp shift the model lacks, Rician noise and a bias field
#                                                                         fem-mesh, fem-solve, fem-warp, reg-synth, reg-invert, reg-warp
#   3. the model: a coarser FE mesh of breast tissue + pectoral muscle    fem-mesh
#   4. θ* = argmin Φ_MSE(θ), each evaluation FE + warp + affine + FFD     reg-optimise → mri2mri-eval.sh
#      (started from the minimum of an image-shape misfit, FE + warp only: the registration's
#      capture range is limited, and far from θ_true a failed registration reports a small |T_r|)
#   5. tables (θ* vs θ_true, landmark distances, T/T_m/T_r), verification, figures, VTU, summary.md
# Usage: mri2mri.sh [--preset ci|demo|full] [--no-extra] [--volunteers "v1 v2"] [--cell-size MM]
#                   [--ffd "REG-FFD ARGS"] [--max-evaluations N] [--shape-evaluations N] [--tag NAME]
#                   [--no-figures] OUT_DIR
# A volunteer's phantom and truth (OUT/vN/phantom, truth, acquired_*) are reused when they were
# made with the same settings, so runs that only change the model (--cell-size, --ffd, --tag) share
# them; the model's outputs go to OUT/vN/TAG (default TAG: model). The tools must be on PATH
# (scripts/demo.sh puts build/bin there). Env: REGFEM_MRI2MRI_MAX_EVALUATIONS and
# REGFEM_MRI2MRI_SHAPE_EVALUATIONS cap the evaluations of stage 2 (Φ_MSE) and stage 1 (shape).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
preset=demo; extra=1; volunteers="v1 v2"; cell=""; ffd=""; maxeval=""; shape_eval=""; tag=model; figures=1
while [[ $# -gt 1 ]]; do
  case "$1" in
    --preset) preset="$2"; shift 2 ;;
    --no-extra) extra=0; shift ;;
    --volunteers) volunteers="$2"; shift 2 ;;
    --cell-size) cell="$2"; shift 2 ;;
    --ffd) ffd="$2"; shift 2 ;;
    --max-evaluations) maxeval="$2"; shift 2 ;;
    --shape-evaluations) shape_eval="$2"; shift 2 ;;
    --tag) tag="$2"; shift 2 ;;
    --no-figures) figures=0; shift ;;
    *) echo "mri2mri.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[[ $# -eq 1 ]] || { echo "usage: mri2mri.sh [--preset ci|demo|full] [--no-extra] [--volunteers LIST] [--cell-size MM] [--ffd ARGS] [--max-evaluations N] [--shape-evaluations N] [--tag NAME] [--no-figures] OUT_DIR" >&2; exit 2; }
mkdir -p "$1"; out="$(cd "$1" && pwd)"
log() { echo "mri2mri: $*" >&2; }

# Speed-accuracy presets: voxel size, truth and model FE cell sizes (mm), FFD settings, optimiser budget.
case "$preset" in
  ci)   VOXEL="4 4 6";     TRUTH_CELL=10; CELL=15; FFD_ARGS="--spacing 16 --levels 2 --metric ncc --max-iterations 30"; SHAPE_EVAL=8;  MAXEVAL=5 ;;
  demo) VOXEL="3 3 5";     TRUTH_CELL=7;  CELL=10; FFD_ARGS="--spacing 12 --levels 3 --metric ncc --max-iterations 40"; SHAPE_EVAL=14; MAXEVAL=12 ;;
  full) VOXEL="1.5 1.5 2.5"; TRUTH_CELL=5; CELL=7; FFD_ARGS="--spacing 10 --levels 3 --metric ncc --max-iterations 80"; SHAPE_EVAL=20; MAXEVAL=25 ;;
  *) echo "mri2mri.sh: unknown preset $preset" >&2; exit 2 ;;
esac
# NCC, not the seed's NMI: on these phantom pairs reg-ffd/reg-affine's NMI line search often finds no
# descent from the start (1 iteration, T_r = 0, so Φ_MSE = 0 at a wrong θ); NCC (same T2 contrast in
# prone and supine) registers them (docs/mri2mri.md). --ffd "... --metric nmi" restores NMI.
AFFINE_ARGS="--metric ncc"
[[ -n "$cell" ]] && CELL="$cell"
if [[ -n "$ffd" ]]; then FFD_ARGS="$ffd"; [[ "$ffd" == *nmi* ]] && AFFINE_ARGS="--metric nmi --bins 32"; fi
MAXEVAL="${maxeval:-${REGFEM_MRI2MRI_MAX_EVALUATIONS:-$MAXEVAL}}"
SHAPE_EVAL="${shape_eval:-${REGFEM_MRI2MRI_SHAPE_EVALUATIONS:-$SHAPE_EVAL}}"
FACET_DISTANCE=3
BULK_RATIO=50
# θ box (Pa), searched in log θ; BOBYQA starts at the box's geometric centre.
THETA_BOX="75:750:237"

# Two volunteers of different geometry; θ_true from the seed's Table 1 (Pa). The extra deformation
# goes caudal in volunteer 1 and cranial in volunteer 2, as the z-components of the seed's Table 3.
volunteer_setup() {
  case "$1" in
    v1) SEED=11; RADII="60 55"; PROJ=60; TB=106; TM=190; SLIDE=8; FGF=0.30; EXTRA_MM=-4 ;;
    v2) SEED=23; RADII="50 46"; PROJ=45; TB=377; TM=242; SLIDE=5; FGF=0.40; EXTRA_MM=5 ;;
    *) echo "mri2mri.sh: unknown volunteer $1" >&2; exit 2 ;;
  esac
  [[ $extra -eq 1 ]] || EXTRA_MM=0
}

# FE solve + FE-warp of a volunteer at θ on MESH_DIR's mesh: T_m on the prone grid, sim supine + labels.
truth_forward() {  # VOLUNTEER_DIR MESH_DIR θ_breast θ_muscle OUT_DIR
  "$here/mri2mri-scene.sh" "$2" "$3" "$4" "$5" > "$5/scene.json"
  fem-solve --quiet "$5/scene.json" --report "$5/fem_report.json"
  fem-warp --quiet --mesh "$5/u.vtu" --prone-grid "$1/phantom/prone.nii.gz" --output-forward "$5/Tm.nii.gz" \
    --supine-grid "$1/phantom/prone.nii.gz" --image "$1/phantom/prone.nii.gz" --output-image "$5/sim_supine.nii.gz" \
    --labels "$1/phantom/prone_labels.nii.gz" --output-labels "$5/sim_labels.nii.gz" --report "$5/warp_report.json"
}

make_mesh() {  # VOLUNTEER_DIR MESH_DIR CELL FGF SLIDE
  mkdir -p "$2"
  fem-mesh --quiet "$1/phantom/mesh_labels.nii.gz" -o "$2/mesh.msh" --labels-keep 1 4 --cell-size "$3" \
    --facet-size "$3" --facet-distance "$FACET_DISTANCE" --report "$2/mesh_report.json"
  "$PY" "$here/mri2mri_prep.py" scene-env "$2" "$1" "$4" "$5" "$BULK_RATIO" > "$2/scene.env"
}

for v in $volunteers; do
  volunteer_setup "$v"
  W="$out/$v"; mkdir -p "$W"
  truth_key="voxel=$VOXEL seed=$SEED radii=$RADII proj=$PROJ fgf=$FGF truth_cell=$TRUTH_CELL theta=$TB,$TM slide=$SLIDE extra=$EXTRA_MM"
  if [[ -f "$W/truth.key" && "$(cat "$W/truth.key")" == "$truth_key" && -f "$W/acquired_supine.nii.gz" ]]; then
    log "$v: reusing phantom and truth ($truth_key)"
  else
    rm -f "$W/truth.key"
    log "$v: phantom"
    # shellcheck disable=SC2086
    reg-phantom --quiet -o "$W/phantom" --seed "$SEED" --voxel-size $VOXEL --breast-radii $RADII --projection "$PROJ" \
      --fibroglandular-fraction "$FGF"
    "$PY" "$here/mri2mri_prep.py" mesh-labels "$W/phantom/prone_labels.nii.gz" "$W/phantom/mesh_labels.nii.gz"
    log "$v: truth mesh (cell $TRUTH_CELL mm) and acquired supine at hidden θ_true = ($TB, $TM) Pa"
    T="$W/truth"; mkdir -p "$T"
    make_mesh "$W" "$T" "$TRUTH_CELL" "$FGF" "$SLIDE"
    truth_forward "$W" "$T" "$TB" "$TM" "$T"
    # The deformation the model does not contain: a cranio-caudal shift rising towards the axilla.
    reg-synth --quiet --reference "$W/phantom/prone.nii.gz" --shift-direction 0 0 1 --amplitude "$EXTRA_MM" \
      --ramp-direction 1 0 0 --start 20 --end 140 --output-field "$T/extra.nii.gz"
    reg-invert --quiet "$T/extra.nii.gz" -o "$T/extra_inverse.nii.gz"
    reg-warp --quiet "$T/sim_supine.nii.gz" -t "$T/extra_inverse.nii.gz" -r "$T/sim_supine.nii.gz" --interpolation cubic \
      -o "$T/acquired_clean.nii.gz"
    reg-warp --quiet "$T/sim_labels.nii.gz" -t "$T/extra_inverse.nii.gz" -r "$T/sim_labels.nii.gz" --interpolation nearest \
      -o "$W/acquired_labels.nii.gz"
    reg-synth --quiet --image "$T/acquired_clean.nii.gz" --noise 10 --bias 0.1 --seed "$SEED" -o "$W/acquired_supine.nii.gz"
    # True supine landmarks and the true total motion T_true = E ∘ T_m(θ_true) of prone points.
    reg-warp --quiet "$W/phantom/landmarks.csv" -t "$T/extra.nii.gz" -t "$T/Tm.nii.gz" -o "$W/acquired_landmarks.csv"
    echo "$truth_key" > "$W/truth.key"
  fi
  T="$W/truth"

  M="$W/$tag"; mkdir -p "$M"
  mesh_key="cell=$CELL facet_distance=$FACET_DISTANCE truth=$(cat "$W/truth.key")"
  if [[ -f "$M/mesh.key" && "$(cat "$M/mesh.key")" == "$mesh_key" ]]; then
    log "$v/$tag: reusing model mesh"
  else
    log "$v/$tag: model mesh (cell $CELL mm)"
    make_mesh "$W" "$M" "$CELL" "$FGF" "$SLIDE"
    echo "$mesh_key" > "$M/mesh.key"
  fi
  echo "FFD_ARGS=\"$FFD_ARGS\"" > "$M/ffd.env"
  echo "VOLUNTEER_DIR=\"$W\"" >> "$M/ffd.env"
  echo "AFFINE_ARGS=\"$AFFINE_ARGS\"" >> "$M/ffd.env"

  rm -rf "$M/fit" "$M/fit-shape"; mkdir -p "$M/fit" "$M/fit-shape"
  start=$(date +%s.%N)
  # Stage 1: the image-shape misfit (FE + FE-warp only, no registration) from the box's centre.
  log "$v/$tag: stage 1, shape misfit (at most $SHAPE_EVAL evaluations)"
  MRI2MRI_REGISTER=0 reg-optimise --quiet --param "theta_breast=$THETA_BOX:log" --param "theta_muscle=$THETA_BOX:log" \
    --evaluate "$here/mri2mri-eval.sh $M {theta_breast} {theta_muscle} {dir} {report}" --objective shape_mse \
    --work-dir "$M/fit-shape" --table "$M/fit-shape/evaluations.md" --report "$M/fit-shape/report.json" \
    --max-evaluations "$SHAPE_EVAL" --xtol-rel 0.002 > "$M/fit-shape/best.txt"
  tb0=$(sed -n 's/^theta_breast=//p' "$M/fit-shape/best.txt"); tm0=$(sed -n 's/^theta_muscle=//p' "$M/fit-shape/best.txt")
  # Stage 2: Φ_MSE (seed 000 §2.4) from the stage-1 point, with a small first step.
  log "$v/$tag: stage 2, Φ_MSE from ($tb0, $tm0) Pa (at most $MAXEVAL evaluations, FFD: $FFD_ARGS)"
  reg-optimise --quiet --param "theta_breast=${THETA_BOX%:*}:$tb0:log" --param "theta_muscle=${THETA_BOX%:*}:$tm0:log" \
    --evaluate "$here/mri2mri-eval.sh $M {theta_breast} {theta_muscle} {dir} {report}" --objective phi_mse_mm2 \
    --work-dir "$M/fit" --table "$M/fit/evaluations.md" --report "$M/fit/report.json" --initial-step 0.05 \
    --max-evaluations "$MAXEVAL" --xtol-rel 0.002 > "$M/fit/best.txt"
  end=$(date +%s.%N)
  tb_star=$(sed -n 's/^theta_breast=//p' "$M/fit/best.txt"); tm_star=$(sed -n 's/^theta_muscle=//p' "$M/fit/best.txt")
  awk -v a="$start" -v b="$end" 'BEGIN{printf "%.1f\n", b-a}' > "$M/fit/wall_seconds.txt"

  log "$v/$tag: final evaluation at θ* = ($tb_star, $tm_star) Pa"
  F="$M/final"; "$here/mri2mri-eval.sh" "$M" "$tb_star" "$tm_star" "$F" "$F/objective.json"
  reg-warp --quiet "$W/phantom/landmarks.csv" -t "$F/Tr.nii.gz" -t "$F/Tm.nii.gz" -o "$F/landmarks_T.csv"
  reg-warp --quiet "$W/phantom/landmarks.csv" -t "$F/Tm.nii.gz" -o "$F/landmarks_Tm.csv"
  reg-eval --quiet --landmarks-estimated "$F/landmarks_T.csv" --landmarks-true "$W/acquired_landmarks.csv" --report "$F/tre_T.json" > "$F/tre_T.txt"
  reg-eval --quiet --landmarks-estimated "$F/landmarks_Tm.csv" --landmarks-true "$W/acquired_landmarks.csv" --report "$F/tre_Tm.json" > "$F/tre_Tm.txt"
  # T_r against the extra deformation over the fibroglandular tissue of the simulated supine, and the
  # total T = T_r ∘ T_m against the true motion E ∘ T_m(θ_true) over the prone gland.
  "$PY" "$here/label_mask.py" "$F/sim_labels.nii.gz" "$F/gland_mask.nii.gz" 2
  reg-eval --quiet --field "$F/Tr.nii.gz" --reference-field "$T/extra.nii.gz" --mask "$F/gland_mask.nii.gz" \
    --report "$F/extra_recovery.json" > /dev/null
  reg-decompose --quiet --model "$T/Tm.nii.gz" --residual "$T/extra.nii.gz" --labels "$W/phantom/prone_labels.nii.gz" \
    --label 2 --table "$F/table3_true.md" --report "$F/decompose_true.json" > /dev/null
  reg-compose --quiet "$F/Tr.nii.gz" "$F/Tm.nii.gz" -o "$F/T.nii.gz" -r "$W/phantom/prone.nii.gz"
  [[ -f "$T/T_true.nii.gz" ]] || reg-compose --quiet "$T/extra.nii.gz" "$T/Tm.nii.gz" -o "$T/T_true.nii.gz" -r "$W/phantom/prone.nii.gz"
  [[ -f "$W/phantom/gland_mask.nii.gz" ]] || "$PY" "$here/label_mask.py" "$W/phantom/prone_labels.nii.gz" "$W/phantom/gland_mask.nii.gz" 2
  reg-eval --quiet --field "$F/T.nii.gz" --reference-field "$T/T_true.nii.gz" --mask "$W/phantom/gland_mask.nii.gz" \
    --report "$F/total_error.json" > /dev/null
  reg-eval --quiet --field "$F/Tm.nii.gz" --reference-field "$T/Tm.nii.gz" --mask "$W/phantom/gland_mask.nii.gz" \
    --report "$F/model_error.json" > /dev/null
  if [[ ! -f "$T/verify.json" ]]; then
    # Registration verification (§2.3): recover the known extra deformation from noise-free images.
    "$PY" "$here/label_mask.py" "$T/sim_labels.nii.gz" "$T/ffd_mask.nii.gz" 1 2 3 6
    # shellcheck disable=SC2086
    reg-ffd --quiet --fixed "$T/sim_supine.nii.gz" --moving "$T/acquired_clean.nii.gz" --fixed-mask "$T/ffd_mask.nii.gz" \
      --output-field "$T/verify_Tr.nii.gz" $FFD_ARGS
    "$PY" "$here/label_mask.py" "$T/sim_labels.nii.gz" "$T/gland_mask.nii.gz" 2
    reg-eval --quiet --field "$T/verify_Tr.nii.gz" --reference-field "$T/extra.nii.gz" --mask "$T/gland_mask.nii.gz" \
      --report "$T/verify.json" > /dev/null
  fi
  if [[ $figures -eq 1 ]]; then
    at=$(awk -F, '$1=="tumour"{print $2, $3, $4}' "$W/acquired_landmarks.csv")
    # shellcheck disable=SC2086
    {
      reg-snapshot --quiet "$F/sim_supine.nii.gz" -o "$F/fig_model_simulated.png" --plane axial --at $at --overlay-labels "$F/sim_labels.nii.gz" --title "$v: model-simulated supine, theta*"
      reg-snapshot --quiet "$W/acquired_supine.nii.gz" -o "$F/fig_acquired.png" --plane axial --at $at --title "$v: acquired supine"
      reg-snapshot --quiet "$F/sim_supine.nii.gz" -o "$F/fig_Tr_arrows.png" --plane axial --at $at --field "$F/Tr.nii.gz" --title "$v: T_r"
      reg-snapshot --quiet "$F/sim_supine.nii.gz" -o "$F/fig_Tr_arrows_coronal.png" --plane coronal --at $at --field "$F/Tr.nii.gz" --title "$v: T_r (coronal)"
      reg-warp --quiet "$W/acquired_supine.nii.gz" -t "$F/Tr.nii.gz" -r "$F/sim_supine.nii.gz" -o "$F/acquired_registered.nii.gz"
      reg-snapshot --quiet "$F/acquired_registered.nii.gz" -o "$F/fig_registration_simulated.png" --plane axial --at $at --title "$v: acquired pulled back through T_r"
      reg-snapshot --quiet "$F/sim_supine.nii.gz" -o "$F/fig_difference_before.png" --plane axial --at $at --difference "$W/acquired_supine.nii.gz" --difference-range 400 --title "$v: difference before T_r"
      reg-snapshot --quiet "$F/sim_supine.nii.gz" -o "$F/fig_difference_after.png" --plane axial --at $at --difference "$F/acquired_registered.nii.gz" --difference-range 400 --title "$v: difference after T_r"
    }
    reg-warp --quiet "$W/phantom/skin.ply" -t "$F/Tm.nii.gz" -o "$F/supine_skin.ply"
    reg-sample-field --quiet --transform "$F/Tr.nii.gz" --mesh "$F/supine_skin.ply" -o "$F/supine_skin_Tr.vtu"
  fi
  echo "$tb_star $tm_star $TB $TM" > "$M/theta.txt"
done

"$PY" "$here/mri2mri_summary.py" "$out" "$tag" $volunteers > "$out/summary-$tag.md"
[[ "$tag" == model ]] && cp "$out/summary-$tag.md" "$out/summary.md"
log "summary: $out/summary-$tag.md"
