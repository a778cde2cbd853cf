#!/usr/bin/env bash
# Prints the prone→supine FE scene for θ = (θ_breast, θ_muscle) in Pa (seed 000 §2.2):
# two neo-Hookean regions (mesh region 1 = breast tissue: fat, gland, skin, tumour; region 4 =
# pectoral muscle), nearly incompressible (K = BULK_RATIO·μ), densities per the seed (breast:
# volume-weighted fat 928 / fibroglandular 1035 kg/m³; muscle 1060). The prone configuration is
# taken as the stress-free reference and loaded by supine gravity (−y, 9.81 m/s²); the seed's
# unloaded-reference step (Rajagopal 2007) is a later issue and would replace the reference mesh
# here. The posterior muscle surface (SLIDE_NODES: mesh surface interface_0_4 on the chest-wall
# cylinder) slides along the chest wall with a linear gradient from the sternal edge (x = 0,
# fixed) to the observed axillary displacement; the field-of-view cut planes are held (medial
# x plane: symmetry; cranial and caudal z planes: z fixed, sliding in x–y).
# Usage: mri2mri-scene.sh VOLUNTEER_DIR THETA_BREAST THETA_MUSCLE OUT_DIR  (reads VOLUNTEER_DIR/scene.env)
set -euo pipefail
tb="$2"; tm="$3"
# Paths inside a scene are relative to the scene file: write absolute ones.
vol="$(cd "$1" && pwd)"; mkdir -p "$4"; out="$(cd "$4" && pwd)"
# shellcheck source=/dev/null
source "$vol/scene.env"
SLIDE_NODES="$vol/slide_nodes.json"
kb=$(awk -v m="$tb" -v r="$BULK_RATIO" 'BEGIN{printf "%.6g", m*r}')
km=$(awk -v m="$tm" -v r="$BULK_RATIO" 'BEGIN{printf "%.6g", m*r}')
cat <<JSON
{
  "mesh": {"file": "$vol/mesh.msh"},
  "materials": [
    {"region": [1], "model": "neo-hookean", "shear_modulus_pa": $tb, "bulk_modulus_pa": $kb,
     "density_kg_m3": $BREAST_DENSITY, "name": "breast"},
    {"region": [4], "model": "neo-hookean", "shear_modulus_pa": $tm, "bulk_modulus_pa": $km,
     "density_kg_m3": 1060, "name": "pectoral muscle"}
  ],
  "loads": [{"type": "gravity", "acceleration_m_s2": [0, ${GRAVITY_Y:--9.81}, 0]}],
  "boundaries": [
    {"type": "linear-displacement", "nodes": {"list": $(cat "$SLIDE_NODES")},
     "from_point_mm": [$STERNAL_X, 0, 0], "to_point_mm": [$AXILLARY_X, 0, 0],
     "from_displacement_mm": [0, 0, 0], "to_displacement_mm": [$AXILLARY_SLIDE_X, $AXILLARY_SLIDE_Y, 0]},
    {"type": "symmetry", "nodes": {"box": {"min_mm": [-1e6, -1e6, -1e6], "max_mm": [$MEDIAL_X, 1e6, 1e6]}}, "normal": [1, 0, 0]},
    {"type": "fixed", "nodes": {"box": {"min_mm": [-1e6, -1e6, -1e6], "max_mm": [1e6, 1e6, $CAUDAL_Z]}}, "components": ["z"]},
    {"type": "fixed", "nodes": {"box": {"min_mm": [-1e6, -1e6, $CRANIAL_Z], "max_mm": [1e6, 1e6, 1e6]}}, "components": ["z"]}
  ],
  "solver": {"element": "tet4-locking-free", "min_load_step": ${MIN_LOAD_STEP:-0.01}},
  "output": {"mesh": "$out/u.vtu", "report": "$out/fem_scene_report.json"}
}
JSON
