#!/usr/bin/env bash
# reg-remesh (longest-edge bisection) and reg-laplace --face-points / --max-edge on a surface
# with one long, steep sliver strip (the phantom skin's lateral wall in miniature): a landmark
# inside the strip is 15 mm from every vertex, so the vertex constraint refuses it
# (--max-snap) while a face point takes it exactly; bad input gives one line, exit 1, no output.
set -euo pipefail
bin="$1"; scratch="$2"
rm -rf "$scratch"; mkdir -p "$scratch"; cd "$scratch"
fail() { echo "FAIL: $*" >&2; exit 1; }
# A 40 x 40 mm floor (z = 0) of 10 mm squares, and a wall x = 40, 0 <= y <= 40, 0 <= z <= 31
# spanned by one strip of faces per 10 mm of y (31 mm tall). Open surface (boundary loop).
python3() { "${REGFEM_PYTHON:-/usr/bin/python3}" "$@"; }
python3 - <<'PY'
v, f = [], []
def vid(p):
    if p not in v: v.append(p)
    return v.index(p)
for j in range(4):
    for i in range(4):
        a, b, c, d = [vid(p) for p in ((10*i, 10*j, 0), (10*i+10, 10*j, 0), (10*i+10, 10*j+10, 0), (10*i, 10*j+10, 0))]
        f += [(a, b, c), (a, c, d)]
for j in range(4):
    a, b, c, d = [vid(p) for p in ((40, 10*j, 0), (40, 10*j, 31), (40, 10*j+10, 31), (40, 10*j+10, 0))]
    f += [(a, c, b), (a, d, c)]
with open("wall.ply", "w") as o:
    o.write(f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    for p in v: o.write("%g %g %g\n" % p)
    for t in f: o.write("3 %d %d %d\n" % t)
open("src.csv", "w").write("name,x,y,z\nwall_mid,40,15,15.5\nfloor,15,15,0\n")
open("dst.csv", "w").write("name,x,y,z\nwall_mid,43,15,14\nfloor,15,15,2\n")
PY
"$bin/reg-remesh" --quiet wall.ply --max-edge 6 -o fine.ply --report remesh.json
python3 - <<'PY'
import json
r = json.load(open("remesh.json"))
assert r["converged"] and r["residual"] <= 6.0, r
assert r["euler_characteristic"] == 1, r          # still a disc
assert r["details"]["vertices_after"] > r["details"]["vertices_before"], r
PY
# Vertex constraint: the wall landmark is 15.5 mm from every vertex -> refused.
if "$bin/reg-laplace" --quiet wall.ply --source-landmarks src.csv --target-landmarks dst.csv --fixed-boundary -o v.ply 2> err.txt; then
  fail "reg-laplace accepted a landmark 15 mm from every vertex"
fi
grep -q "wall_mid.*--max-snap" err.txt || fail "unexpected message: $(cat err.txt)"
[[ ! -e v.ply ]] || fail "partial output after an error"
# Face points: taken where they are, met to a small fraction of the 3.4 mm pull.
"$bin/reg-laplace" --quiet wall.ply --source-landmarks src.csv --target-landmarks dst.csv --fixed-boundary --face-points \
  --arap 10 --output-constrained pins.csv -o fp.ply --report fp.json
# ... and on a refined copy (output keeps the input's vertices and faces).
"$bin/reg-laplace" --quiet wall.ply --source-landmarks src.csv --target-landmarks dst.csv --fixed-boundary --face-points \
  --max-edge 6 -o fpr.ply --report fpr.json
python3 - <<'PY'
import json, csv
for name in ("fp.json", "fpr.json"):
    r = json.load(open(name))
    assert r["max_snap_mm"] < 1e-9, r
    assert r["face_point_error_mm"] < 0.2, r
    assert r["laplacian"]["details"]["face_points"] == 2, r
assert json.load(open("fpr.json"))["refinement"]["details"]["splits"] > 0
pins = [row for row in csv.reader(open("pins.csv")) if row and row[0] != "name"]
assert {p[0].rsplit("_", 1)[0] for p in pins} == {"wall_mid", "floor"}, pins
def count(path):
    h = open(path, "rb").read().split(b"end_header")[0].decode()
    return [int(l.split()[-1]) for l in h.splitlines() if l.startswith("element")]
assert count("fpr.ply") == count("wall.ply"), (count("fpr.ply"), count("wall.ply"))
PY
# Bad input: one line, exit 1, nothing written.
for args in "--max-edge 0" "--max-edge -2"; do
  # shellcheck disable=SC2086
  if "$bin/reg-remesh" --quiet wall.ply $args -o bad.ply 2> err.txt; then fail "reg-remesh accepted $args"; fi
  [[ $(wc -l < err.txt) -eq 1 ]] || fail "more than one line: $(cat err.txt)"
  [[ ! -e bad.ply ]] || fail "partial output"
done
if "$bin/reg-remesh" --quiet missing.ply -o bad.ply 2> err.txt; then fail "missing input accepted"; fi
grep -q "missing.ply" err.txt || fail "message does not name the file: $(cat err.txt)"
if "$bin/reg-laplace" --quiet wall.ply --source-landmarks src.csv --target-landmarks dst.csv --face-points --face-weight 0 -o bad.ply 2> err.txt; then
  fail "--face-weight 0 accepted"
fi
grep -q "face-weight" err.txt || fail "unexpected message: $(cat err.txt)"
echo "remesh_facepoints: ok"
