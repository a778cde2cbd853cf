#!/usr/bin/env bash
# fe_synth.sh — FE-driven synthesis of prone→supine cases from ONE prone geometry (issue 8):
# a sweep of material parameters through libfem gives forward prone→supine fields, supine
# surfaces and supine landmarks, so a ground-truth dataset can be grown from one scan.
#
#   fe_synth.sh geometry OUT [--seed S] [--voxel "2.5 2.5 4"] [--cell MM] [--radii "ML CC"] [--projection MM] [--skin MM]
#       the prone geometry: reg-phantom (prone MRI, labels, skin, chest wall, landmarks), the open
#       skin (field-of-view cut planes dropped), breast-base points, the prone volume mask
#       (tissue labels 1 2 3 4 6), the FE mesh (fem-mesh, coarse: --cell 18 mm and a 5 mm skin by
#       default, so that a solve takes seconds), and
#       scene.env (field-of-view planes, sliding surface).
#   fe_synth.sh sweep-list N SEED > sweep.tsv
#       N random scenes: case mu_pa skin_ratio tilt_deg boundary slide_mm (tab separated).
#       mu ~ U(100, 400) Pa, skin ratio ~ U(2, 10), lateral gravity tilt ~ U(-15, 15) deg,
#       boundary fixed | sliding (posterior muscle surface held, or slid 0–8 mm with a linear
#       gradient from the sternum, seed 000 §2.2).
#   fe_synth.sh scene GEOM MU SKIN_RATIO TILT BOUNDARY SLIDE OUT_DIR > scene.json
#   fe_synth.sh case GEOM OUT_DIR MU SKIN_RATIO TILT BOUNDARY SLIDE
#       one scene: fem-solve → fem-warp (forward field on the prone grid) → supine skin
#       (reg-warp), supine landmarks (nipple, tumour, sternal, base points, glands),
#       supine tissue mask; case.json records the parameters and the solver report. A solution
#       with an element below min det F $REGFEM_MIN_ELEMENT_J (default 0.05) is refused. Written in
#       OUT_DIR.tmp and renamed at the end, so a case directory exists whole or not at all.
#   fe_synth.sh knownwarp-case GEOM OUT_DIR AMPLITUDE WARP_SEED
#       a cheap stand-in for FE (tests, throughput): the same prone phantom under reg-phantom's
#       analytic known warp (nipple sag AMPLITUDE mm, random bumps from WARP_SEED); same outputs.
#   fe_synth.sh sweep GEOM SWEEP.tsv OUT_ROOT
#       runs every row whose OUT_ROOT/<case> is missing (resumable); a failed row is reported
#       on stderr and the others go on; exit status 1 if any failed.
#
# Gravity: the prone configuration is the reference, loaded by prone gravity +y; the supine
# load replaces it, so the body force is g_supine − g_prone = 9.81·(sin t, −cos t − 1, 0) m/s²
# (t = lateral tilt, positive towards patient left). Materials: breast (fat, gland, tumour)
# neo-Hookean μ, skin μ·SKIN_RATIO, pectoral muscle 2μ, bulk modulus 50× shear.
# Tools from $REGFEM_BIN (default build/bin next to this script) or PATH.
# shellcheck source=lib/common.bash
source "$(dirname "${BASH_SOURCE[0]}")/lib/common.bash" fe_synth
number() { [[ "$2" =~ ^-?[0-9]+([.][0-9]*)?([eE][-+]?[0-9]+)?$ ]] || die "$1 '$2' is not a number"; }
THREADS="${REGFEM_THREADS:-1}"
# A converged FE solution is refused as truth when an element has lost most of its volume
# (min det F below this): nearly incompressible tissue under gravity does not do that; the
# averaged-pressure tet's volumetric mode does (docs/fem.md). The kept cases of the session-3
# sweep reach 0.08–0.52; the μ 112 Pa case that only converges with the trust region, 0.03.
MIN_ELEMENT_J="${REGFEM_MIN_ELEMENT_J:-0.05}"
number REGFEM_MIN_ELEMENT_J "$MIN_ELEMENT_J"

cmd_geometry() {
  local out="$1"; shift
  local seed=1 voxel="2.5 2.5 4" cell=18 radii="60 55" proj="" skin=5
  while [[ $# -gt 0 ]]; do
    case "$1" in
      --seed) seed="$2"; shift 2 ;; --voxel) voxel="${2//,/ }"; shift 2 ;; --cell) cell="$2"; shift 2 ;;
      --radii) radii="$2"; shift 2 ;; --projection) proj="$2"; shift 2 ;; --skin) skin="$2"; shift 2 ;;
      *) die "geometry: unknown option $1" ;;
    esac
  done
  local tmp="$out.tmp"; rm -rf "$tmp"; mkdir -p "$tmp"
  local extra=""; [[ -n "$proj" ]] && extra="--projection $proj"
  # The phantom options, kept so that known-warp cases rebuild the same prone geometry.
  echo "--seed $seed --voxel-size $voxel --breast-radii $radii $extra --skin-thickness $skin --medial-extent 15 \
--chest-wall-depth 10 --noise 0 --ascii-ply --mesh-spacing 3" > "$tmp/phantom_args.txt"
  # shellcheck disable=SC2046
  T reg-phantom --quiet -o "$tmp/phantom" $(cat "$tmp/phantom_args.txt") --report "$tmp/phantom_report.json"
  "$PY" "$here/dvf_tools.py" open-skin "$tmp/phantom/skin.ply" "$tmp/skin_open.ply"
  local cx; cx=$("$PY" -c "import csv;print([r for r in csv.reader(open('$tmp/phantom/landmarks.csv')) if r[0]=='nipple'][0][1])")
  # shellcheck disable=SC2086
  "$PY" "$here/dvf_tools.py" base-points "$tmp/skin_open.ply" "$tmp/phantom/landmarks.csv" "$tmp/landmarks.csv" \
    --centre "$cx" 0 --radii $radii
  "$PY" "$here/label_mask.py" "$tmp/phantom/prone_labels.nii.gz" "$tmp/prone_mask.nii.gz" 1 2 3 4 6
  if [[ "${REGFEM_FE_SYNTH_NO_MESH:-0}" == 1 ]]; then rm -rf "$out"; mv "$tmp" "$out"; return; fi
  T fem-mesh --quiet "$tmp/phantom/prone_labels.nii.gz" -o "$tmp/mesh.msh" --labels-keep 1 2 3 4 6 --cell-size "$cell" \
    --facet-size "$cell" --facet-distance 4 --report "$tmp/mesh_report.json" --threads "$THREADS"
  "$PY" - "$tmp" > "$tmp/scene.env" <<'PY'
import sys, nibabel as nib, numpy as np
w = sys.argv[1]
img = nib.load(w + "/phantom/prone.nii.gz")
a = img.affine; n = np.array(img.shape[:3]); sp = np.abs(np.diag(a[:3, :3]))
lo = a[:3, 3]; hi = a[:3, 3] + np.diag(a[:3, :3]) * (n - 1)
print("SLIDING_SURFACE=interface_0_4"); print("STERNAL_X=0"); print(f"AXILLARY_X={hi[0]:.3f}")
print(f"MEDIAL_X={lo[0] + 0.75 * sp[0]:.3f}")
print(f"CAUDAL_Z={lo[2] + 0.75 * sp[2]:.3f}"); print(f"CRANIAL_Z={hi[2] - 0.75 * sp[2]:.3f}")
PY
  rm -rf "$out"; mv "$tmp" "$out"
}

cmd_sweep_list() {
  local n="$1" seed="$2"
  "$PY" - "$n" "$seed" <<'PY'
import sys, numpy as np
n, seed = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(seed)
print("case\tmu_pa\tskin_ratio\ttilt_deg\tboundary\tslide_mm")
for i in range(n):
    b = "fixed" if rng.random() < 0.5 else "sliding"
    print("case_%04d\t%.1f\t%.2f\t%.1f\t%s\t%.1f" % (i + 1, rng.uniform(100, 400), rng.uniform(2, 10),
          rng.uniform(-15, 15), b, rng.uniform(0, 8) if b == "sliding" else 0.0))
PY
}

cmd_scene() {
  local geom="$1" mu="$2" skin="$3" tilt="$4" boundary="$5" slide="$6" out="$7"
  # shellcheck source=/dev/null
  source "$geom/scene.env"
  local ms mm kb ks km ax ay
  ms=$(awk -v m="$mu" -v r="$skin" 'BEGIN{printf "%.6g", m*r}')
  mm=$(awk -v m="$mu" 'BEGIN{printf "%.6g", 2*m}')
  kb=$(awk -v m="$mu" 'BEGIN{printf "%.6g", 50*m}'); ks=$(awk -v m="$ms" 'BEGIN{printf "%.6g", 50*m}')
  km=$(awk -v m="$mm" 'BEGIN{printf "%.6g", 50*m}')
  ax=$(awk -v t="$tilt" 'BEGIN{printf "%.6f", 9.81*sin(t*3.14159265358979/180)}')
  ay=$(awk -v t="$tilt" 'BEGIN{printf "%.6f", -9.81*cos(t*3.14159265358979/180)-9.81}')
  local posterior
  case "$boundary" in
    fixed) posterior="{\"type\": \"fixed\", \"nodes\": {\"surface\": \"$SLIDING_SURFACE\"}}" ;;
    sliding) posterior="{\"type\": \"linear-displacement\", \"nodes\": {\"surface\": \"$SLIDING_SURFACE\"},
     \"from_point_mm\": [$STERNAL_X, 0, 0], \"to_point_mm\": [$AXILLARY_X, 0, 0],
     \"from_displacement_mm\": [0, 0, 0], \"to_displacement_mm\": [$slide, 0, 0]}" ;;
    *) die "boundary must be fixed or sliding (not '$boundary')" ;;
  esac
  cat <<JSON
{
  "mesh": {"file": "$geom/mesh.msh"},
  "materials": [
    {"region": [1, 2, 6], "model": "neo-hookean", "shear_modulus_pa": $mu, "bulk_modulus_pa": $kb, "density_kg_m3": 1000, "name": "breast"},
    {"region": [3], "model": "neo-hookean", "shear_modulus_pa": $ms, "bulk_modulus_pa": $ks, "density_kg_m3": 1000, "name": "skin"},
    {"region": [4], "model": "neo-hookean", "shear_modulus_pa": $mm, "bulk_modulus_pa": $km, "density_kg_m3": 1060, "name": "pectoral muscle"}
  ],
  "loads": [{"type": "gravity", "acceleration_m_s2": [$ax, $ay, 0]}],
  "boundaries": [
    $posterior,
    {"type": "symmetry", "nodes": {"box": {"min_mm": [-1e6, -1e6, -1e6], "max_mm": [$MEDIAL_X, 1e6, 1e6]}}, "normal": [1, 0, 0]},
    {"type": "fixed", "nodes": {"box": {"min_mm": [-1e6, -1e6, -1e6], "max_mm": [1e6, 1e6, $CAUDAL_Z]}}, "components": ["z"]},
    {"type": "fixed", "nodes": {"box": {"min_mm": [-1e6, -1e6, $CRANIAL_Z], "max_mm": [1e6, 1e6, 1e6]}}, "components": ["z"]}
  ],
  "solver": {"element": "tet4-locking-free"},
  "output": {"mesh": "$out/u.vtu", "report": "$out/fem_report.json"}
}
JSON
}

cmd_case() {
  local geom="$1" out="$2" mu="$3" skin="$4" tilt="$5" boundary="$6" slide="$7"
  number mu_pa "$mu"; number skin_ratio "$skin"; number tilt_deg "$tilt"; number slide_mm "$slide"
  [[ -f "$geom/mesh.msh" && -f "$geom/scene.env" ]] || die "$geom: not a geometry folder (run fe_synth.sh geometry)"
  geom="$(cd "$geom" && pwd)"
  local tmp="$out.tmp"; rm -rf "$tmp"; mkdir -p "$tmp"; tmp="$(cd "$tmp" && pwd)"
  local t0=$SECONDS
  cmd_scene "$geom" "$mu" "$skin" "$tilt" "$boundary" "$slide" "$tmp" > "$tmp/scene.json"
  T fem-solve --quiet --threads "$THREADS" "$tmp/scene.json" --report "$tmp/fem_solve.json"
  local t1=$SECONDS minj
  minj=$("$PY" -c 'import json, sys; print(json.load(open(sys.argv[1]))["details"]["min_element_j"])' "$tmp/fem_solve.json")
  if awk -v j="$minj" -v t="$MIN_ELEMENT_J" 'BEGIN { exit !(j < t) }'; then
    rm -rf "$tmp"
    die "$out: the FE solution has a collapsed element (min det F $minj < $MIN_ELEMENT_J, REGFEM_MIN_ELEMENT_J): not used as truth"
  fi
  # Forward field on the prone image grid: prone point p → p + u(p); 0 outside the mesh.
  T fem-warp --quiet --mesh "$tmp/u.vtu" --prone-grid "$geom/phantom/prone.nii.gz" --output-forward "$tmp/u_prone.nii.gz" \
    --outside nearest --supine-grid "$geom/phantom/prone.nii.gz" --labels "$geom/phantom/prone_labels.nii.gz" \
    --output-labels "$tmp/supine_labels.nii.gz"
  T reg-warp --quiet "$geom/skin_open.ply" -t "$tmp/u_prone.nii.gz" -o "$tmp/supine_skin.ply"
  T reg-warp --quiet --allow-outside "$geom/landmarks.csv" -t "$tmp/u_prone.nii.gz" -o "$tmp/supine_landmarks.csv"
  "$PY" "$here/label_mask.py" "$tmp/supine_labels.nii.gz" "$tmp/supine_mask.nii.gz" 1 2 3 4 6
  local cpu tmp_times="$tmp/times.txt"; times > "$tmp_times"; cpu=$(tail -1 "$tmp_times" | awk '{ s = 0; for (i = 1; i <= 2; ++i) { split($i, a, "m"); s += a[1] * 60 + a[2] } printf "%.2f", s }')
  cat > "$tmp/case.json" <<JSON
{"params": {"mu_pa": $mu, "skin_ratio": $skin, "tilt_deg": $tilt, "boundary": "$boundary", "slide_mm": $slide},
 "geometry": "$geom", "seconds": {"fem_solve": $((t1 - t0)), "total": $((SECONDS - t0)), "cpu": $cpu}}
JSON
  rm -rf "$out"; mv "$tmp" "$out"
}

cmd_knownwarp_case() {
  local geom="$1" out="$2" amp="$3" wseed="$4"
  number amplitude_mm "$amp"; number warp_seed "$wseed"
  [[ -f "$geom/phantom_args.txt" ]] || die "$geom: not a geometry folder (run fe_synth.sh geometry)"
  local tmp="$out.tmp"; rm -rf "$tmp"; mkdir -p "$tmp"
  local t0=$SECONDS
  # shellcheck disable=SC2046
  T reg-phantom --quiet -o "$tmp/phantom" $(cat "$geom/phantom_args.txt") --known-warp --warp-amplitude "$amp" --warp-seed "$wseed"
  # u_true_inverse pushes prone points into the warped ("supine") space: the forward field.
  mv "$tmp/phantom/u_true_inverse.nii.gz" "$tmp/u_prone.nii.gz"
  T reg-warp --quiet "$geom/skin_open.ply" -t "$tmp/u_prone.nii.gz" -o "$tmp/supine_skin.ply"
  T reg-warp --quiet --allow-outside "$geom/landmarks.csv" -t "$tmp/u_prone.nii.gz" -o "$tmp/supine_landmarks.csv"
  "$PY" "$here/label_mask.py" "$tmp/phantom/warped_labels.nii.gz" "$tmp/supine_mask.nii.gz" 1 2 3 4 6
  rm -rf "$tmp/phantom"
  cat > "$tmp/case.json" <<JSON
{"params": {"source": "known-warp", "amplitude_mm": $amp, "warp_seed": $wseed}, "geometry": "$geom",
 "seconds": {"total": $((SECONDS - t0))}}
JSON
  rm -rf "$out"; mv "$tmp" "$out"
}

cmd_sweep() {
  local geom="$1" list="$2" root="$3" failed=0
  mkdir -p "$root"
  while IFS=$'\t' read -r name mu skin tilt boundary slide; do
    [[ "$name" == case || -z "$name" ]] && continue
    if [[ -f "$root/$name/case.json" ]]; then echo "fe_synth: $name done" >&2; continue; fi
    echo "fe_synth: $name (mu $mu Pa, skin x$skin, tilt $tilt deg, $boundary $slide mm)" >&2
    if ! (cmd_case "$geom" "$root/$name" "$mu" "$skin" "$tilt" "$boundary" "$slide") 2> "$root/$name.log"; then
      echo "fe_synth: $name FAILED: $(tail -1 "$root/$name.log")" >&2; failed=1
      rm -rf "$root/$name.tmp"
    fi
  done < "$list"
  return $failed
}

[[ $# -ge 1 ]] || die "usage: fe_synth.sh geometry|sweep-list|scene|case|sweep ... (see the header)"
sub="$1"; shift
case "$sub" in
  geometry) [[ $# -ge 1 ]] || die "usage: fe_synth.sh geometry OUT [options]"; cmd_geometry "$@" ;;
  sweep-list) [[ $# -eq 2 ]] || die "usage: fe_synth.sh sweep-list N SEED"; cmd_sweep_list "$@" ;;
  scene) [[ $# -eq 7 ]] || die "usage: fe_synth.sh scene GEOM MU SKIN_RATIO TILT BOUNDARY SLIDE OUT_DIR"; cmd_scene "$@" ;;
  case) [[ $# -eq 7 ]] || die "usage: fe_synth.sh case GEOM OUT_DIR MU SKIN_RATIO TILT BOUNDARY SLIDE"; cmd_case "$@" ;;
  knownwarp-case) [[ $# -eq 4 ]] || die "usage: fe_synth.sh knownwarp-case GEOM OUT_DIR AMPLITUDE WARP_SEED"; cmd_knownwarp_case "$@" ;;
  sweep) [[ $# -eq 3 ]] || die "usage: fe_synth.sh sweep GEOM SWEEP.tsv OUT_ROOT"; cmd_sweep "$@" ;;
  *) die "unknown subcommand $sub" ;;
esac
