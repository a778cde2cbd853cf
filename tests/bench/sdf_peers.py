#!/usr/bin/env python3
"""Peers for bench-sdf on the same inputs: OpenVDB (pyopenvdb mesh -> level set, dense) and
scipy.ndimage.distance_transform_edt. Usage: sdf_peers.py WORKDIR RUNS (WORKDIR from
bench-sdf --out). Prints medians side by side with regfem's figures (regfem.json)."""
import json
import os
import statistics
import sys
import time

import numpy as np


def median_time(runs, f):
    """Medians of wall-clock and process CPU time (all threads) over runs, and the last result."""
    walls, cpus, out = [], [], None
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        out = f()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus), out


def main():
    work, runs = sys.argv[1], int(sys.argv[2])
    ours = json.load(open(os.path.join(work, "regfem.json")))
    rows = []
    # Mesh -> dense SDF.
    mg = ours["mesh_grid"]
    n, origin, h = mg["size"], mg["origin"], mg["spacing"]
    pts = np.fromfile(os.path.join(work, "mesh_points.f32"), dtype=np.float32).reshape(-1, 3)
    tris = np.fromfile(os.path.join(work, "mesh_triangles.i32"), dtype=np.int32).reshape(-1, 3)
    ref = np.fromfile(os.path.join(work, "mesh_sdf.f32"), dtype=np.float32).reshape(n, n, n).transpose(2, 1, 0)
    ours_t = ours["mesh_sdf"]["winding"]["seconds"]
    ours_c = ours["mesh_sdf"]["winding"].get("cpu_seconds", float("nan"))
    rows.append(("mesh SDF %d^3, %d tri" % (n, len(tris)), "regfem (exact, winding)", ours_t, ours_c, 0.0, 1.0))
    try:
        import pyopenvdb as vdb

        xform = vdb.createLinearTransform(voxelSize=h)
        local = (pts - np.float32(origin)).astype(np.float32)   # voxel (0,0,0) at the grid origin

        def run_vdb():
            g = vdb.FloatGrid.createLevelSetFromPolygons(local, triangles=tris, transform=xform, halfWidth=float(n))
            a = np.zeros((n, n, n), dtype=np.float32)
            g.copyToArray(a, ijk=(0, 0, 0))
            return a

        t, c, a = median_time(min(runs, 3), run_vdb)
        print("OpenVDB dense level set: wall %.3f s, cpu %.3f s (medians)" % (t, c), flush=True)
        err = float(np.max(np.abs(a - ref)))
        agree = float(np.mean((a < 0) == (ref < 0)))
        rows.append(("", "OpenVDB %s (python3-openvdb)" % ".".join(str(x) for x in getattr(vdb, "LIBRARY_VERSION", ())), t, c, err, agree))
    except ImportError as e:
        rows.append(("", "OpenVDB not available (%s)" % e, float("nan"), float("nan"), float("nan"), float("nan")))
    # Mask -> SDF.
    kg = ours["mask_grid"]
    nm, hm = kg["size"], kg["spacing"]
    mask = np.fromfile(os.path.join(work, "mask.u8"), dtype=np.uint8).reshape(nm, nm, nm).astype(bool)
    mref = np.fromfile(os.path.join(work, "mask_sdf.f32"), dtype=np.float32).reshape(nm, nm, nm)
    rows.append(("mask SDF %d^3" % nm, "regfem (exact EDT, cell faces)", ours["mask_sdf"]["seconds"],
                 ours["mask_sdf"].get("cpu_seconds", float("nan")), 0.0, 1.0))
    try:
        from scipy import ndimage

        def run_scipy():
            s = (hm, hm, hm)
            return np.where(mask, -ndimage.distance_transform_edt(mask, sampling=s),
                            ndimage.distance_transform_edt(~mask, sampling=s))

        t, c, a = median_time(min(runs, 3), run_scipy)
        print("scipy EDT: wall %.3f s, cpu %.3f s (medians)" % (t, c), flush=True)
        # scipy measures to the nearest other-class voxel centre, ours to the nearest other-class
        # cell: |a| - |ours| lies in [h/2, sqrt(3) h/2] (h/2 across a face, sqrt(3) h/2 diagonally).
        diff = np.abs(a) - np.abs(mref)
        rows.append(("", "scipy %s distance_transform_edt" % __import__("scipy").__version__, t, c,
                     float(np.max(np.abs(diff))), float(np.mean((a < 0) == (mref < 0)))))
    except ImportError as e:
        rows.append(("", "scipy not available (%s)" % e, float("nan"), float("nan"), float("nan"), float("nan")))

    print("\nside by side (medians; shared, noisy machine, load average %s):" % " ".join(open("/proc/loadavg").read().split()[:3]))
    print("%-26s %-36s %8s %8s %13s %9s %10s %10s" % ("case", "tool", "wall s", "cpu s", "max|diff| mm", "sign agr",
                                                   "wall ratio", "cpu ratio"))
    base = None
    for case, tool, t, c, err, agree in rows:
        if case:
            base = (t, c)
        rw = (t / base[0]) if (base and t == t) else float("nan")
        rc = (c / base[1]) if (base and c == c and base[1] == base[1]) else float("nan")
        print("%-26s %-36s %8.3f %8.3f %13.3g %9.4f %9.2fx %9.2fx" % (case, tool, t, c, err, agree, rw, rc))
    print("(ratio = peer time / regfem time: > 1 means regfem is faster)")
    print("(max|diff| against regfem's exact field; for scipy it is the centre-vs-cell convention gap, "
          "at most sqrt(3) h/2 = %.3f mm)" % (3 ** 0.5 * hm / 2))


if __name__ == "__main__":
    main()
