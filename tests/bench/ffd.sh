#!/usr/bin/env bash
# FFD benchmark: regfem reg-ffd vs elastix (B-spline, 3 resolutions; Mattes MI as in its model
# zoo, its NormalizedMutualInformation metric, and elastix-5vox: Mattes with reg-ffd's automatic final
# spacing, 5 voxels, where that is under the zoo's 10 mm) and plastimatch (B-spline, MI; and MSE on the
# mono-modal pair as a check of its field convention) on the same digital-phantom pairs with a
# known field; time (wall clock and CPU = user + sys, whole process incl. I/O) and field RMSE
# inside the breast, medians over REPEATS runs (PEER_REPEATS for the secondary peer rows).
# regfem-linear is reg-ffd with --interpolation linear (the default before cubic sampling); regfem-all is
# reg-ffd with every fixed voxel sampled (--max-samples 0; the default caps them at 262144); regfem-cap32
# adds the second cap, 32 samples per control point of each level (--max-samples-per-control-point 32);
# regfem-1m-cap32 is both caps moved along the trade, 2^20 samples per level and 32 per control point
# (--max-samples 1048576 --max-samples-per-control-point 32: every voxel of a 1.368 mm finest level,
# thinner coarse levels; session 10); regfem-uniform is reg-ffd with the uniform sample draw of
# sessions 1-9 (--sample-gradient-weight 0; the default, 0.3, favours the fixed image's edges) and
# regfem-edge1 the stronger edge weight 1 (better on same-grid pairs, worse on the 2 mm multi-offset one);
# regfem-bins128 is reg-ffd with --bins 128 at the finest level (the coarse levels at --coarse-bins, 64;
# 128 at every level stalled them, session 9); regfem-quick is reg-ffd --preset quick (32 samples per
# control point, edge weight 1, the automatic spacing at least 2 slices; session 11: for images of a
# million voxels and more, REPEATS runs like regfem). Since session 14 reg-ffd's default is --preset
# auto: quick from a million fixed voxels up (the 1.368 and 0.684 mm pairs), so there regfem and
# regfem-quick run the same settings and every regfem-* variant row is quick plus its one change;
# regfem-default is --preset default (the settings below a million voxels, at any size). regfem-smooth
# is reg-ffd with both images smoothed by half the in-plane voxel along every axis (--smoothing VOXEL/2;
# session 15; on two grids the default smooths by half a voxel per axis, so there the row differs only
# through-plane; since session 16 the same on one grid for the mono-modal pairs, which the contrast
# test finds of one contrast; on the one-grid multimodal pairs, left unsmoothed by the default, the
# row costs accuracy).
# regfem-affine / regfem-rigid are reg-ffd --affine-first affine / rigid (session 17: an affine stage
# inside reg-ffd before the lattice levels, for pairs whose motion reaches the borders of the field of
# view); elastix-affine is its like for like, elastix's usual affine-then-B-spline recipe (elastix -p
# affine -p bspline, Mattes MI both, the B-spline stage the zoo's above). Run them on GLOBAL_BUMP pairs.
# The pairs (bench-ffd prepare --render analytic, the default): fixed and moving rendered from the
# phantom's analytic anatomy like two acquisitions (own noise each; the multi-modal moving image
# in a second contrast applied per partial-volume sub-sample). Secondary rows mono-resample /
# multi-resample: the session-3 pair (--render resample: fixed = the noisy prone image resampled
# by cubic B-spline, an inverse crime; multi = the remap of the rendered noisy image), regfem only.
# Rows mono-offset / multi-offset: the same pairs with the moving image rendered on a grid shifted
# by OFFSET voxels along every axis (two scans never share a grid; the same-grid pairs reward the
# coincidence, docs/register.md session 5); regfem at its default (--overlap auto: fixed-domain,
# margin 3 there, 2 on one grid), regfem-drop (--overlap drop: the default before session 6, and on
# one grid in sessions 6-12; also on the same-grid pairs) and elastix (PEER_REPEATS runs).
# Then a speed-accuracy sweep of reg-ffd (spacing x levels x iterations x bins, both pairs).
#
#   tests/bench/ffd.sh [BUILD_DIR] [OUT_DIR]
#   env: REPEATS (3), PEER_REPEATS (1), THREADS (2), SWEEP (1 | quick | 0), SWEEP_ONLY (0), VOXEL (1.368),
#        OFFSET (0.5 voxel; 0: no offset rows), PV_STEP (the phantom's partial-volume sub-sample
#        spacing in mm, bench-ffd prepare --pv-step; empty: the phantom default, ≤ 1 mm and ≥ 2 per axis),
#        PAIRS / TOOLS (a subset of the table's pairs / tools; default all), SEED (the phantom seed of
#        the pairs, 1; the pairs are cached in OUT_DIR: give each seed its own), GLOBAL_BUMP (mm,
#        bench-ffd prepare --global-bump: a smooth motion on top of the known warp that reaches the
#        field of view's borders, where the known warp vanishes; empty: none; its own OUT_DIR too)
#
# The machine is shared and noisy: quote medians, compare only runs of the same session.
set -euo pipefail
src="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$src/build}"; out="${2:-$src/build/bench-ffd}"
bin="$build/bin"; repeats="${REPEATS:-3}"; peer_repeats="${PEER_REPEATS:-1}"; threads="${THREADS:-2}"; voxel="${VOXEL:-1.368}"
command -v elastix >/dev/null && command -v plastimatch >/dev/null || "$src/scripts/setup.sh" --bench
mkdir -p "$out"
export OMP_NUM_THREADS="$threads"
# Oversubscribed machines: spinning OpenMP threads steal the cores the others need.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"

now() { date +%s.%N; }
# CPU seconds (user + sys) of the children run so far, from bash's `times`.
# Runs in the main shell (not in $(...)), sets CPU.
cpu() {
  times > "$out/.times"
  CPU=$(awk 'NR == 2 { split($1, u, /[ms]/); split($2, s, /[ms]/); print u[1] * 60 + u[2] + s[1] * 60 + s[2] }' "$out/.times")
}
median() { sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }

cat > "$out/elastix_bspline.txt" <<'PAR'
// elastix B-spline registration as in its model zoo (par0000-like), 3 resolutions, MI.
(FixedInternalImagePixelType "float")
(MovingInternalImagePixelType "float")
(FixedImageDimension 3)
(MovingImageDimension 3)
(UseDirectionCosines "true")
(Registration "MultiResolutionRegistration")
(Interpolator "BSplineInterpolator")
(ResampleInterpolator "FinalBSplineInterpolator")
(Resampler "DefaultResampler")
(FixedImagePyramid "FixedSmoothingImagePyramid")
(MovingImagePyramid "MovingSmoothingImagePyramid")
(Optimizer "AdaptiveStochasticGradientDescent")
(Transform "BSplineTransform")
(Metric "AdvancedMattesMutualInformation")
(NumberOfHistogramBins 32)
(NumberOfResolutions 3)
(FinalGridSpacingInPhysicalUnits 10.0)
(GridSpacingSchedule 4.0 2.0 1.0)
(HowToCombineTransforms "Compose")
(MaximumNumberOfIterations 500)
(NumberOfSpatialSamples 2048)
(NewSamplesEveryIteration "true")
(ImageSampler "RandomCoordinate")
(BSplineInterpolationOrder 1)
(FinalBSplineInterpolationOrder 3)
(DefaultPixelValue 0)
(WriteResultImage "false")
(ResultImagePixelType "float")
(ResultImageFormat "nii.gz")
(AutomaticTransformInitialization "false")
(AutomaticScalesEstimation "true")
PAR

# The affine stage of elastix-affine: the B-spline file's settings (3 resolutions, Mattes MI, adaptive
# SGD; no automatic initialisation: the pairs share their world frame) with an affine transform and
# 250 iterations a resolution, as its model zoo's affine recipes.
sed -e 's/(Transform "BSplineTransform")/(Transform "AffineTransform")/' -e 's/(MaximumNumberOfIterations 500)/(MaximumNumberOfIterations 250)/' \
  -e '/FinalGridSpacingInPhysicalUnits/d' -e '/GridSpacingSchedule/d' -e '/^\/\//d' "$out/elastix_bspline.txt" > "$out/elastix_affine.txt"

sed -e 's/(Metric "AdvancedMattesMutualInformation")/(Metric "NormalizedMutualInformation")/' \
  "$out/elastix_bspline.txt" > "$out/elastix_bspline_nmi.txt"
# Like with like: reg-ffd's automatic final spacing is 5 fixed voxels, at most 10 mm (6.84 mm at
# 1.368 mm voxels); elastix-5vox is the model-zoo run with that final spacing (only where it is
# under the zoo's 10 mm).
auto_spacing=$(awk -v v="$voxel" 'BEGIN {s = 5 * v; if (s > 10) s = 10; printf "%g", s}')
sed -e "s/(FinalGridSpacingInPhysicalUnits 10.0)/(FinalGridSpacingInPhysicalUnits $auto_spacing)/" \
  "$out/elastix_bspline.txt" > "$out/elastix_bspline_5vox.txt"
fine_peer=""; awk -v s="$auto_spacing" 'BEGIN {exit !(s < 10)}' && fine_peer=elastix-5vox

# plastimatch: its field (vf_out) holds ITK (LPS) components on the fixed grid, hence
# `evaluate --lps`. MI with 32 bins, L-BFGS-B, 3 stages 40/20/10 mm at subsampling 4-4-2/2-2-1/1-1-1.
plastimatch_parms() {  # $1 dir $2 output vf $3 metric
  cat <<PAR
[GLOBAL]
fixed=$1/fixed.nii.gz
moving=$1/moving.nii.gz
vf_out=$2

[STAGE]
xform=bspline
optim=lbfgsb
impl=plastimatch
metric=$3
mi_histogram_bins=32
threading=openmp
max_its=100
grid_spac=40 40 40
res=4 4 2

[STAGE]
max_its=100
grid_spac=20 20 20
res=2 2 1

[STAGE]
max_its=100
grid_spac=10 10 10
res=1 1 1
PAR
}

table="$out/ffd-bench.md"
{
  echo "| pair | tool | runs | wall s (median) | CPU s (median) | RMSE mm | p95 mm | max mm | min det J |"
  echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
} > "$table"

offset="${OFFSET:-0.5}"
pairs="mono multi"; [ "$offset" != 0 ] && pairs="$pairs mono-offset multi-offset"
# PAIRS / TOOLS (env, optional): run only these pairs / tools of the table (e.g. at VOXEL=0.684,
# where the whole table takes long): PAIRS="mono multi" TOOLS="regfem elastix elastix-nmi".
for pair in ${PAIRS:-$pairs mono-resample multi-resample}; do
  [ "${SWEEP_ONLY:-0}" = 1 ] && break
  d="$out/$pair"; [ "${pair%-offset}" != "$pair" ] && d="$out/$pair$offset"; mkdir -p "$d"
  render=analytic; case $pair in *-resample) render=resample ;; esac
  [ -f "$d/u_true.nii.gz" ] || "$bin/bench-ffd" prepare "$d" --voxel "$voxel" --seed "${SEED:-1}" --render $render $(case $pair in multi*) echo --multimodal ;; esac) \
    $(case $pair in *-offset) echo --moving-offset "$offset" ;; esac) ${PV_STEP:+--pv-step "$PV_STEP"} \
    ${GLOBAL_BUMP:+--global-bump "$GLOBAL_BUMP"}
  tools="regfem regfem-quick regfem-default regfem-uniform regfem-edge1 regfem-all regfem-cap32 regfem-1m-cap32 regfem-bins128 regfem-linear regfem-drop regfem-smooth regfem-affine regfem-rigid elastix elastix-nmi elastix-affine $fine_peer plastimatch"; [ $pair = mono ] && tools="$tools plastimatch-mse"
  case $pair in *-resample) tools="regfem" ;; *-offset) tools="regfem regfem-quick regfem-default regfem-uniform regfem-edge1 regfem-all regfem-cap32 regfem-drop regfem-smooth regfem-affine regfem-rigid elastix elastix-nmi elastix-affine $fine_peer" ;; esac
  if [ -n "${TOOLS:-}" ]; then
    kept=""; for tool in $tools; do case " $TOOLS " in *" $tool "*) kept="$kept $tool" ;; esac; done; tools="$kept"
  fi
  for tool in $tools; do
    : > "$d/$tool.times"; : > "$d/$tool.cpu"
    n=$repeats; case $tool in elastix-nmi|elastix-5vox|plastimatch*|regfem-drop|regfem-cap32|regfem-1m-cap32|regfem-bins128|regfem-uniform|regfem-edge1|regfem-smooth|regfem-rigid) n=$peer_repeats ;; esac
    case $pair/$tool in *-offset/elastix) n=$peer_repeats ;; esac
    for r in $(seq "$n"); do
      t0=$(now); cpu; c0=$CPU
      case $tool in
        regfem|regfem-quick|regfem-default|regfem-uniform|regfem-edge1|regfem-all|regfem-cap32|regfem-1m-cap32|regfem-bins128|regfem-linear|regfem-drop|regfem-smooth|regfem-affine|regfem-rigid)
          interp=cubic; [ $tool = regfem-linear ] && interp=linear
          overlap=auto; [ $tool = regfem-drop ] && overlap=drop
          samples=(); [ $tool = regfem-all ] && samples=(--max-samples 0)
          [ $tool = regfem-cap32 ] && samples=(--max-samples-per-control-point 32)
          [ $tool = regfem-1m-cap32 ] && samples=(--max-samples 1048576 --max-samples-per-control-point 32)
          [ $tool = regfem-bins128 ] && samples=(--bins 128)
          [ $tool = regfem-uniform ] && samples=(--sample-gradient-weight 0)
          [ $tool = regfem-edge1 ] && samples=(--sample-gradient-weight 1)
          [ $tool = regfem-quick ] && samples=(--preset quick)
          [ $tool = regfem-default ] && samples=(--preset default)
          [ $tool = regfem-smooth ] && samples=(--smoothing "$(awk -v v="$voxel" 'BEGIN {print v / 2}')")
          [ $tool = regfem-affine ] && samples=(--affine-first affine)
          [ $tool = regfem-rigid ] && samples=(--affine-first rigid)
          "$bin/reg-ffd" --quiet --threads "$threads" --fixed "$d/fixed.nii.gz" --moving "$d/moving.nii.gz" \
            --interpolation $interp --overlap $overlap "${samples[@]}" --output-field "$d/${tool}_u.nii.gz" --report "$d/$tool.json" ;;
        elastix|elastix-nmi|elastix-5vox|elastix-affine)
          par=(-p "$out/elastix_bspline.txt"); [ $tool = elastix-nmi ] && par=(-p "$out/elastix_bspline_nmi.txt")
          [ $tool = elastix-5vox ] && par=(-p "$out/elastix_bspline_5vox.txt")
          [ $tool = elastix-affine ] && par=(-p "$out/elastix_affine.txt" -p "$out/elastix_bspline.txt")
          rm -rf "$d/$tool"; mkdir -p "$d/$tool"
          elastix -f "$d/fixed.nii.gz" -m "$d/moving.nii.gz" "${par[@]}" -out "$d/$tool" \
            -threads "$threads" > "$d/$tool/log.txt" 2>&1
          # The last stage's parameters chain the earlier ones: its field is the whole transform.
          last=$(( ${#par[@]} / 2 - 1 ))
          transformix -def all -tp "$d/$tool/TransformParameters.$last.txt" -out "$d/$tool" > "$d/$tool/tlog.txt" 2>&1 ;;
        plastimatch|plastimatch-mse)
          metric=mi; [ $tool = plastimatch-mse ] && metric=mse
          plastimatch_parms "$d" "$d/${tool}_u.nii.gz" $metric > "$d/$tool.parms"
          plastimatch register "$d/$tool.parms" > "$d/$tool.log" 2>&1 ;;
      esac
      echo "$(now) - $t0" | bc -l >> "$d/$tool.times"
      cpu; echo "$CPU - $c0" | bc -l >> "$d/$tool.cpu"
    done
    case $tool in
      regfem*) ev=$("$bin/bench-ffd" evaluate "$d" "$d/${tool}_u.nii.gz") ;;
      elastix*) ev=$("$bin/bench-ffd" evaluate "$d" "$(ls "$d"/$tool/deformationField.*)" --lps) ;;
      plastimatch*) ev=$("$bin/bench-ffd" evaluate "$d" "$d/${tool}_u.nii.gz" --lps) ;;
    esac
    read -r rmse mx p95 jmin folded <<< "$ev"
    t=$(median < "$d/$tool.times"); c=$(median < "$d/$tool.cpu")
    printf "| %s | %s | %d | %.1f | %.1f | %.3f | %.3f | %.2f | %.3f |\n" "$pair" "$tool" "$n" "$t" "$c" "$rmse" "$p95" "$mx" "$jmin" >> "$table"
    echo "$pair $tool: ${t}s wall, ${c}s CPU, RMSE ${rmse} mm" >&2
  done
done
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)" >> "$table"
# The issue's figures: multi / mono RMSE, and elastix / regfem time (medians).
if [ "${SWEEP_ONLY:-0}" != 1 ]; then
  col() { awk -F'|' -v p="$1" -v t="$2" -v c="$3" '{gsub(/ /,"",$2); gsub(/ /,"",$3)} $2==p && $3==t {gsub(/ /,"",$c); print $c}' "$table"; }
  # a / b to two decimals, or "–" where a row is missing (PAIRS / TOOLS subsets).
  ratio() { if [ -n "$1" ] && [ -n "$2" ]; then echo "$1 / $2" | bc -l | cut -c1-4; else echo "–"; fi; }
  for p in $pairs; do
    [ -n "$(col "$p" regfem 6)" ] || continue
    echo "$p: CPU elastix/regfem $(ratio "$(col "$p" elastix 6)" "$(col "$p" regfem 6)")x," \
      "wall $(ratio "$(col "$p" elastix 5)" "$(col "$p" regfem 5)")x," \
      "RMSE regfem/elastix $(ratio "$(col "$p" regfem 7)" "$(col "$p" elastix 7)")x" \
      "(elastix-nmi $(ratio "$(col "$p" regfem 7)" "$(col "$p" elastix-nmi 7)")x$([ -n "$fine_peer" ] && echo ", elastix-5vox $(ratio "$(col "$p" regfem 7)" "$(col "$p" elastix-5vox 7)")x"))" >> "$table"
  done
  for p in $pairs; do
    [ -n "$(col "$p" regfem-quick 6)" ] || continue
    echo "$p, --preset quick: CPU elastix/regfem $(ratio "$(col "$p" elastix 6)" "$(col "$p" regfem-quick 6)")x" \
      "(elastix-nmi $(ratio "$(col "$p" elastix-nmi 6)" "$(col "$p" regfem-quick 6)")x)," \
      "RMSE regfem/elastix $(ratio "$(col "$p" regfem-quick 7)" "$(col "$p" elastix 7)")x" \
      "(elastix-nmi $(ratio "$(col "$p" regfem-quick 7)" "$(col "$p" elastix-nmi 7)")x)" >> "$table"
  done
  for p in $pairs; do
    [ -n "$(col "$p" regfem-affine 6)" ] && [ -n "$(col "$p" elastix-affine 6)" ] || continue
    echo "$p, affine first (regfem-affine / elastix-affine): CPU elastix/regfem" \
      "$(ratio "$(col "$p" elastix-affine 6)" "$(col "$p" regfem-affine 6)")x," \
      "RMSE regfem/elastix $(ratio "$(col "$p" regfem-affine 7)" "$(col "$p" elastix-affine 7)")x" >> "$table"
  done
  echo "multi / mono RMSE (regfem): $(ratio "$(col multi regfem 7)" "$(col mono regfem 7)")x" \
    "(resampled session-3 pair: $(ratio "$(col multi-resample regfem 7)" "$(col mono-resample regfem 7)")x)" >> "$table"
fi
cat "$table"

[ "${SWEEP:-1}" = 0 ] && exit 0
# Speed-accuracy sweep on both pairs (one run each); the default is marked.
# SWEEP=1: the full grid auto/5/10/20 mm x 2/3 levels x 50/150 iterations x 32/64 bins (32 rows; auto =
# reg-ffd's default final spacing, 5 fixed voxels, at most 10 mm);
# SWEEP=quick: 16 rows around the default (3 at the automatic spacing), trilinear sampling included (what docs/register.md shows). SWEEP_ONLY=1 skips the
# peer table (reuses OUT/mono and OUT/multi).
configs=()
if [ "${SWEEP:-1}" = quick ]; then
  configs=("auto 3 150 64" "auto 3 150 96" "auto 2 150 64" "5 3 150 32" "5 3 150 64" "10 2 150 32" "10 2 150 64"
           "10 3 150 32" "10 3 150 64" "10 3 50 64" "10 3 150 96" "20 3 150 32" "20 3 150 64" "10 3 150 64 linear"
           "10 3 150 32 linear" "10 3 150 64 cubic 1e-5")
else
  for spacing in auto 5 10 20; do for levels in 2 3; do for its in 50 150; do for bins in 32 64; do
    configs+=("$spacing $levels $its $bins")
  done; done; done; done
fi
sweep="$out/ffd-sweep.md"
{
  echo "| spacing mm | levels | max iterations | bins | interpolation | finest tolerance | mono wall s | mono CPU s | mono RMSE mm | multi wall s | multi CPU s | multi RMSE mm | multi / mono |"
  echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
} > "$sweep"
for cfg in "${configs[@]}"; do
  read -r spacing levels its bins interp ftol <<< "$cfg"; interp="${interp:-cubic}"; ftol="${ftol:-1e-4}"
  row=""
  for pair in mono multi; do
    d="$out/$pair"
    t0=$(now); cpu; c0=$CPU
    "$bin/reg-ffd" --quiet --threads "$threads" --fixed "$d/fixed.nii.gz" --moving "$d/moving.nii.gz" \
      --output-field "$d/sweep_u.nii.gz" $([ $spacing = auto ] || echo --spacing $spacing) --levels $levels --max-iterations $its --bins $bins \
      --interpolation $interp --finest-tolerance $ftol
    t=$(echo "$(now) - $t0" | bc -l); cpu; c=$(echo "$CPU - $c0" | bc -l)
    read -r rmse mx p95 jmin folded <<< "$("$bin/bench-ffd" evaluate "$d" "$d/sweep_u.nii.gz")"
    row="$row $(printf "| %.1f | %.1f | %.3f " "$t" "$c" "$rmse")"
    [ $pair = mono ] && mono_rmse=$rmse || multi_rmse=$rmse
  done
  mark=""; [ $spacing = auto ] && [ $levels = 3 ] && [ $its = 150 ] && [ $bins = 64 ] && [ $interp = cubic ] && [ $ftol = 1e-4 ] && mark=" **(default)**"
  printf "| %s | %s | %s | %s | %s | %s%s %s| %.2f |\n" $spacing $levels $its $bins $interp $ftol "$mark" "$row" "$(echo "$multi_rmse / $mono_rmse" | bc -l)" >> "$sweep"
done
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)" >> "$sweep"
cat "$sweep"
