#!/usr/bin/env bash
# Mesh convergence of the prone→supine phantom solve, seed 000 style (Babarenda Gamage 2017
# §2.4: the displacement of a few embedded points, their change between successive mesh
# refinements against the number of DOF). The phantom, meshes and scenes are those of
# pipelines/mri2mri.sh (demo preset, volunteer v1: tests/bench/fem-phantom.sh), meshed at the
# CGAL cell sizes given (default 14 10 7 5 mm), tet4-locking-free, θ = (106, 190) Pa.
# Embedded points: the centroid c of the breast region (label 1) of the coarsest mesh and
# c ± h/4 along x, y and z (h: the region's bounding-box half-size), kept when they lie in the
# breast region of every mesh; u there by linear interpolation in the containing tet.
# Prints one row per mesh: nodes, DOF (3·nodes), tets, max |u|, u at each point, max and rms
# |Δu| over the points against the previous (coarser) mesh, and fem-solve wall/CPU seconds.
# A mesh whose solve fails gets a row marked False (with the load factor reached).
# The machine is shared: the CPU times are the fair figure (each row also gives the 1-minute
# load average when its solve started).
# A cell "14r1" is the 14 mm mesh refined uniformly once (8 tets per tet, msh_refine.py; "14r2"
# twice): nested meshes with one geometry, the element's own discretisation error (the CGAL
# meshes of different cell sizes are not nested and their boundaries differ).
# REGFEM_CONV_SOLVER: a JSON object merged into each scene's "solver" (e.g. '{"element": "tet10"}'
# or '{"trust_region": "never"}'); REGFEM_CONV_TAG: a suffix of the per-mesh result files so that
# several configurations share one work folder (meshes are made once).
#   tests/bench/fem-convergence.sh [BUILD_DIR] [WORK_DIR] [CELL_MM...]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
build=$(cd "${1:-$root/build}" && pwd)
W=${2:-$(mktemp -d)}
shift $(( $# >= 2 ? 2 : $# ))
cells=("$@")
[[ ${#cells[@]} -gt 0 ]] || cells=(14 10 7 5)
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
SOLVER_JSON="${REGFEM_CONV_SOLVER:-{\}}"
TAG="${REGFEM_CONV_TAG:-}"
mkdir -p "$W"
W=$(cd "$W" && pwd)
echo "== phantom mesh convergence ($(nproc) cores, OMP_NUM_THREADS=${OMP_NUM_THREADS:-unset}; solver overrides $SOLVER_JSON; $(uptime | sed 's/.*load/load/'))"
[[ -f "$W/phantom/mesh_labels.nii.gz" ]] || {
  "$build/bin/reg-phantom" --quiet -o "$W/phantom" --seed 11 --voxel-size 3 3 5 --breast-radii 60 55 \
    --projection 60 --fibroglandular-fraction 0.30
  "$PY" "$root/pipelines/mri2mri_prep.py" mesh-labels "$W/phantom/prone_labels.nii.gz" "$W/phantom/mesh_labels.nii.gz"
}
dirs=()
for cell in "${cells[@]}"; do
  M="$W/cell$cell"; mkdir -p "$M"; dirs+=("$M")
  if [[ $cell =~ ^(.+)r([0-9]+)$ ]]; then
    # Nested: the mesh of cell ${BASH_REMATCH[1]} refined uniformly ${BASH_REMATCH[2]} times (msh_refine.py).
    base=${BASH_REMATCH[1]} levels=${BASH_REMATCH[2]}
    src=$W/cell$base; [[ $levels -gt 1 ]] && src=$W/cell${base}r$((levels - 1))
    [[ -f "$src/mesh.msh" ]] || { echo "cell $cell: mesh $src/mesh.msh is missing (list its coarser cells first)" >&2; exit 1; }
    [[ -f "$M/mesh.msh" ]] || "$PY" "$here/msh_refine.py" "$src/mesh.msh" "$M/mesh.msh"
  else
    [[ -f "$M/mesh.msh" ]] || "$build/bin/fem-mesh" --quiet "$W/phantom/mesh_labels.nii.gz" -o "$M/mesh.msh" \
      --labels-keep 1 4 --cell-size "$cell" --facet-size "$cell" --facet-distance 3 --report "$M/mesh_report.json"
  fi
  "$PY" "$root/pipelines/mri2mri_prep.py" scene-env "$M" "$W" 0.30 8 50 > "$M/scene.env"
  "$root/pipelines/mri2mri-scene.sh" "$M" 106 190 "$M" |
    "$PY" -c 'import json,sys; s=json.load(sys.stdin); s["output"]["nodal_displacement_csv"]=sys.argv[1]; s["output"].pop("mesh", None); s.setdefault("solver", {}).update(json.loads(sys.argv[2])); print(json.dumps(s))' \
      "$M/u$TAG.csv" "$SOLVER_JSON" > "$M/scene$TAG.json"
  [[ -f "$M/u$TAG.csv" ]] && continue  # solved before (delete u$TAG.csv to re-time)
  cut -d' ' -f1 /proc/loadavg > "$M/load$TAG"
  t0=$(date +%s.%N)
  rc=0
  /usr/bin/time -f "%U %S" -o "$M/time$TAG" "$build/bin/fem-solve" --quiet "$M/scene$TAG.json" --report "$M/fem_report$TAG.json" \
    || rc=$?
  echo "$(echo "$(date +%s.%N) - $t0" | bc) $(tail -1 "$M/time$TAG")" > "$M/time$TAG"
  [[ $rc -eq 0 ]] || echo "   cell $cell mm: fem-solve failed (exit $rc); the table marks it"
done
"$PY" - "$TAG" "${dirs[@]}" <<'PY'
import json, sys
import numpy as np

def read_tets(path):
    lines = open(path).read().split("\n")
    i = lines.index("$Nodes"); n = int(lines[i + 1])
    nodes = np.array([[float(v) for v in ln.split()[1:4]] for ln in lines[i + 2:i + 2 + n]])
    k = lines.index("$Elements"); tets, labels = [], []
    for ln in lines[k + 2:k + 2 + int(lines[k + 1])]:
        p = [int(v) for v in ln.split()]
        if p[1] == 4:  # 4-node tet: number, type, ntags, physical, ..., nodes
            tets.append([q - 1 for q in p[3 + p[2]:7 + p[2]]]); labels.append(p[3])
    return nodes, np.array(tets), np.array(labels)

def locate(nodes, tets, pts):
    """(tet index, barycentric weights) per point; index -1 outside."""
    a = nodes[tets[:, 0]]
    T = np.stack([nodes[tets[:, j]] - a for j in (1, 2, 3)], axis=2)  # (m, 3, 3)
    Tinv = np.linalg.inv(T)
    out = []
    for p in pts:
        l = np.einsum("mij,mj->mi", Tinv, p - a)
        w = np.column_stack([1 - l.sum(1), l])
        inside = np.where(w.min(1) >= -1e-9)[0]
        out.append((int(inside[0]), w[inside[0]]) if inside.size else (-1, None))
    return out

import os
meshes, failed = [], []
tag = sys.argv[1]
for d in sys.argv[2:]:
    nodes, tets, labels = read_tets(d + "/mesh.msh")
    rep = json.load(open(d + f"/fem_report{tag}.json"))
    wall, us, ss = (float(v) for v in open(d + f"/time{tag}").read().split()[-3:])
    load = open(d + f"/load{tag}").read().strip() if os.path.exists(d + f"/load{tag}") else "?"
    m = dict(dir=d, nodes=nodes, tets=tets, labels=labels, rep=rep, wall=wall, cpu=us + ss, load=load)
    if not os.path.exists(d + f"/u{tag}.csv"):
        failed.append(m)
        continue
    # Corner-node displacements (a tet10 solve appends midside nodes after the mesh nodes).
    m["u"] = np.loadtxt(d + f"/u{tag}.csv", delimiter=",", skiprows=1)[:len(nodes), 4:7]
    meshes.append(m)
m0 = meshes[0]
b = m0["tets"][m0["labels"] == 1]
c = m0["nodes"][b].mean(axis=(0, 1))
lo, hi = m0["nodes"][b.ravel()].min(0), m0["nodes"][b.ravel()].max(0)
h = (hi - lo) / 2
cand = [c] + [c + s * h[k] / 4 * np.eye(3)[k] for k in range(3) for s in (-1, 1)]
keep = []
for p in cand:
    ok = True
    for m in meshes:
        (t, _), = locate(m["nodes"], m["tets"], [p])
        ok &= t >= 0 and m["labels"][t] == 1
    if ok: keep.append(p)
pts = np.array(keep)
print(f"embedded points ({len(pts)}, mm): " + "; ".join("(%.1f, %.1f, %.1f)" % tuple(p) for p in pts))
print("| cell mm | nodes | DOF | tets | converged | max |u| mm | |u| at the points, mm | max |Δu| mm | rms |Δu| mm | wall s | CPU s | load | steps | trust region |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
prev = None
for m in meshes:
    U = np.array([m["u"][m["tets"][t]].T @ w for t, w in locate(m["nodes"], m["tets"], pts)])
    cell = m["dir"].rsplit("cell", 1)[1]
    dmax = drms = "—"
    if prev is not None:
        d = np.linalg.norm(U - prev, axis=1)
        dmax, drms = f"{d.max():.3f}", f"{np.sqrt((d ** 2).mean()):.3f}"
    umax = np.linalg.norm(m["u"], axis=1).max()
    det = m["rep"]["details"]
    print(f"| {cell} | {len(m['nodes'])} | {det.get('dofs', 3 * len(m['nodes']))} | {len(m['tets'])} | {m['rep'].get('converged')} | "
          f"{umax:.3f} | {' '.join('%.2f' % v for v in np.linalg.norm(U, axis=1))} | {dmax} | {drms} | "
          f"{m['wall']:.1f} | {m['cpu']:.1f} | {m['load']} | {det.get('load_steps')} | {det.get('trust_region')} |")
    prev = U
for m in failed:
    cell = m["dir"].rsplit("cell", 1)[1]
    print(f"| {cell} | {len(m['nodes'])} | {3 * len(m['nodes'])} | {len(m['tets'])} | False "
          f"(λ {m['rep']['details'].get('lambda', 0):.3f}) | — | — | — | — | {m['wall']:.1f} | {m['cpu']:.1f} | {m['load']} | "
          f"{m['rep']['details'].get('load_steps')} | {m['rep']['details'].get('trust_region')} |")
PY
