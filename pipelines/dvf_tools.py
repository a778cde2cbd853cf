"""dvf_tools.py SUBCOMMAND ...: small numpy helpers of the ground-truth DVF pipelines.

The heavy lifting is done by the regfem tools; these helpers only move points between files,
pick landmark subsets, check inputs and score fields (numpy + nibabel, Debian's python3).

  open-skin IN.ply OUT.ply                 drop faces lying on the bounding-box planes (the
                                           field-of-view cut of a box-clipped body surface)
  base-points SKIN.ply LM.csv OUT.csv --centre X Z --radii ML CC
                                           LM + base_{medial,lateral,cranial,caudal}: the most
                                           anterior skin vertex above the mound's edge
  mesh-points MESH.ply OUT.csv --prefix P --every K [--displacement DX DY DZ]
                                           every K-th vertex as landmarks P_i (optionally moved)
  pick LM.csv OUT.csv NAME...              the named landmarks (clear error when one is missing)
  check-landmarks PRONE.csv SUPINE.csv NAME...
                                           both files hold every NAME (one line naming the side)
  zero-outside U.nii.gz MASK.nii.gz OUT.nii.gz [--detj J.nii.gz]
                                           U zeroed outside the mask (learning-grid convention);
                                           prints min and max of det J inside the mask
  check-inside VOLUME.nii.gz LM.csv NAME   the landmark lies inside the prone volume (SDF < 0
                                           or mask > 0.5, trilinear), else one line and exit 1
  validate --u-gt U --u-ref R --mask M --detj J [--lm-prone P --lm-supine S] -o OUT.json
                                           U_GT against a reference field inside the mask
  status --cases C... -o summary.md        state of every case of a workflow folder
  summary DIR... -o TABLE.md               markdown table of validation/attempt JSONs
"""
import argparse
import csv
import json
import math
import os
import struct
import sys

import numpy as np


def die(msg):
    print(msg, file=sys.stderr)
    sys.exit(1)


# ---------------------------------------------------------------- PLY (ascii / binary LE)
_PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h", "ushort": "H",
              "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I", "float": "f", "float32": "f",
              "double": "d", "float64": "d"}


def read_ply(path):
    try:
        f = open(path, "rb")
    except OSError as e:
        die(f"{path}: cannot open ({e.strerror})")
    with f:
        if f.readline().strip() != b"ply":
            die(f"{path}: not a PLY file")
        fmt, elements = None, []
        while True:
            line = f.readline()
            if not line:
                die(f"{path}: truncated header")
            tok = line.decode("ascii", "replace").split()
            if not tok:
                continue
            if tok[0] == "format":
                fmt = tok[1]
            elif tok[0] == "element":
                elements.append([tok[1], int(tok[2]), []])
            elif tok[0] == "property":
                elements[-1][2].append(tok[1:])
            elif tok[0] == "end_header":
                break
        if fmt not in ("ascii", "binary_little_endian"):
            die(f"{path}: unsupported PLY format {fmt}")
        verts, faces = None, []
        body = f.read()
    pos = 0
    if fmt == "ascii":
        lines = body.decode("ascii").split("\n")
        li = 0
    for name, count, props in elements:
        if fmt == "ascii":
            rows = [lines[li + k].split() for k in range(count)]
            li += count
            if name == "vertex":
                idx = [i for i, p in enumerate(props) if p[-1] in ("x", "y", "z")]
                verts = np.array([[float(r[i]) for i in idx] for r in rows]).reshape(-1, 3)
            elif name == "face":
                faces = [[int(v) for v in r[1:1 + int(r[0])]] for r in rows]
            continue
        if all(p[0] != "list" for p in props):
            dt = np.dtype([(p[1], "<" + _PLY_TYPES[p[0]]) for p in props])
            arr = np.frombuffer(body, dtype=dt, count=count, offset=pos)
            pos += dt.itemsize * count
            if name == "vertex":
                verts = np.stack([arr["x"], arr["y"], arr["z"]], 1).astype(np.float64)
        else:
            for _ in range(count):
                row = []
                for p in props:
                    if p[0] == "list":
                        ct, it = _PLY_TYPES[p[1]], _PLY_TYPES[p[2]]
                        n = struct.unpack_from("<" + ct, body, pos)[0]
                        pos += struct.calcsize(ct)
                        row = list(struct.unpack_from("<%d%s" % (n, it), body, pos))
                        pos += n * struct.calcsize(it)
                    else:
                        pos += struct.calcsize(_PLY_TYPES[p[0]])
                if name == "face":
                    faces.append(row)
    if verts is None or not faces:
        die(f"{path}: no vertices or faces")
    tris = np.array([t for t in faces if len(t) == 3], dtype=np.int64)
    return verts, tris


def write_ply(path, verts, tris):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("ply\nformat ascii 1.0\nelement vertex %d\nproperty double x\nproperty double y\nproperty double z\n"
                "element face %d\nproperty list uchar int vertex_indices\nend_header\n" % (len(verts), len(tris)))
        for v in verts:
            f.write("%.10g %.10g %.10g\n" % tuple(v))
        for t in tris:
            f.write("3 %d %d %d\n" % tuple(t))
    os.replace(tmp, path)


# ---------------------------------------------------------------- landmarks
def read_lm(path):
    try:
        rows = list(csv.reader(open(path)))
    except OSError as e:
        die(f"{path}: cannot open ({e.strerror})")
    out = {}
    for r in rows:
        if not r or r[0].startswith("#") or r[0] == "name":
            continue
        if len(r) < 4:
            die(f"{path}: expected name,x,y,z rows")
        out[r[0]] = np.array([float(v) for v in r[1:4]])
    return out


def write_lm(path, lm):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("name,x,y,z\n")
        for k, v in lm.items():
            f.write("%s,%.10g,%.10g,%.10g\n" % (k, v[0], v[1], v[2]))
    os.replace(tmp, path)


# ---------------------------------------------------------------- images
def load_nii(path):
    import nibabel as nib
    try:
        img = nib.load(path)
    except Exception as e:  # nibabel raises several types
        die(f"{path}: cannot read image ({e})")
    return img, np.asarray(img.dataobj)


def trilinear(vol, affine, p):
    """Value of a 3-D array (i, j, k) at world point p (linear; clamped at the border)."""
    ijk = np.linalg.solve(affine, np.append(p, 1.0))[:3]
    n = np.array(vol.shape[:3])
    if np.any(ijk < -0.5) or np.any(ijk > n - 0.5):
        return None
    ijk = np.clip(ijk, 0, n - 1 - 1e-9)
    i0 = np.floor(ijk).astype(int)
    f = ijk - i0
    i1 = np.minimum(i0 + 1, n - 1)
    val = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (f[0] if dx else 1 - f[0]) * (f[1] if dy else 1 - f[1]) * (f[2] if dz else 1 - f[2])
                idx = (i1[0] if dx else i0[0], i1[1] if dy else i0[1], i1[2] if dz else i0[2])
                val = val + w * vol[idx]
    return val


# ---------------------------------------------------------------- subcommands
def cmd_open_skin(a):
    v, t = read_ply(a.input)
    lo, hi = v.min(0), v.max(0)
    tol = 1e-6 * max(1.0, float(np.abs(v).max()))
    keep = []
    for tri in t:
        p = v[tri]
        planar = any(np.all(np.abs(p[:, d] - val) < tol) for d in range(3) for val in (lo[d], hi[d]))
        if not planar:
            keep.append(tri)
    if not keep:
        die(f"{a.input}: every face lies on the bounding box")
    keep = np.array(keep)
    used = np.unique(keep)
    remap = -np.ones(len(v), dtype=np.int64)
    remap[used] = np.arange(len(used))
    write_ply(a.output, v[used], remap[keep])


def cmd_base_points(a):
    v, _ = read_ply(a.skin)
    lm = read_lm(a.landmarks)
    cx, cz = a.centre
    rml, rcc = a.radii
    for name, (x, z) in {"base_medial": (cx - rml, cz), "base_lateral": (cx + rml, cz),
                         "base_cranial": (cx, cz + rcc), "base_caudal": (cx, cz - rcc)}.items():
        d = np.hypot(v[:, 0] - x, v[:, 2] - z)
        near = d < max(3.0, d.min() + 1.0)
        cand = np.where(near)[0]
        lm[name] = v[cand[np.argmax(v[cand, 1])]]
    write_lm(a.output, lm)


def vertex_normals(v, t):
    """Area-weighted unit vertex normals of a triangle mesh (zero where a vertex has no face)."""
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])  # length = 2 x area
    n = np.zeros_like(v)
    for c in range(3):
        np.add.at(n, t[:, c], fn)
    length = np.linalg.norm(n, axis=1)
    return n / np.where(length > 0, length, 1.0)[:, None]


def cmd_mesh_points(a):
    v, t = read_ply(a.mesh)
    normals = vertex_normals(v, t) if a.normals else None
    lm, nm = {}, {}
    for i in range(0, len(v), a.every):
        if normals is not None and not normals[i].any():
            continue  # an isolated vertex has no normal
        lm["%s_%d" % (a.prefix, i)] = v[i] + np.array(a.displacement)
        if normals is not None:
            nm["%s_%d" % (a.prefix, i)] = normals[i]
    write_lm(a.output, lm)
    if a.normals:
        write_lm(a.normals, nm)


def cmd_pick(a):
    lm = read_lm(a.landmarks)
    missing = [n for n in a.names if n not in lm]
    if missing:
        die(f"{a.landmarks}: missing landmark(s) {', '.join(missing)}")
    write_lm(a.output, {n: lm[n] for n in a.names})


def cmd_check_landmarks(a):
    for path in (a.prone, a.supine):
        lm = read_lm(path)
        missing = [n for n in a.names if n not in lm]
        if missing:
            die(f"{path}: missing landmark(s) {', '.join(missing)} (needed on both sides)")


def cmd_check_inside(a):
    img, vol = load_nii(a.volume)
    lm = read_lm(a.landmarks)
    if a.name not in lm:
        die(f"{a.landmarks}: no landmark '{a.name}'")
    val = trilinear(vol.astype(np.float64), img.affine, lm[a.name])
    is_mask = vol.dtype.kind in "ub" or np.array_equal(np.unique(vol), np.unique(vol).clip(0, 1))
    inside = val is not None and (val > 0.5 if is_mask else val < 0)
    if not inside:
        p = lm[a.name]
        die(f"{a.landmarks}: {a.name} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm lies outside the prone volume "
            f"{a.volume}")


def cmd_zero_outside(a):
    import nibabel as nib
    ui, u = load_nii(a.field)
    _, m = load_nii(a.mask)
    inside = m.reshape(m.shape[:3]) > 0.5
    if inside.shape != u.shape[:3]:
        die(f"{a.mask}: grid {inside.shape} differs from the field's {u.shape[:3]}")
    out = np.asarray(u, dtype=np.float32) * inside.reshape(inside.shape + (1,) * (u.ndim - 3))
    img = nib.Nifti1Image(out, ui.affine, ui.header)
    tmp = a.output + ".tmp.nii.gz"
    nib.save(img, tmp)
    os.replace(tmp, a.output)
    if a.detj:
        _, j = load_nii(a.detj)
        jj = j.reshape(j.shape[:3])[inside]
        print("%.6g %.6g" % (jj.min(), jj.max()))


def resample_field(ri, r, affine, shape):
    """Reference field r (on its grid, affine ri) sampled (trilinear) at the voxel centres of a grid."""
    from scipy.ndimage import map_coordinates
    ii, jj, kk = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    world = affine[:3, :3] @ np.stack([ii.ravel(), jj.ravel(), kk.ravel()]) + affine[:3, 3:4]
    idx = np.linalg.solve(ri.affine[:3, :3], world - ri.affine[:3, 3:4])
    out = np.stack([map_coordinates(r[..., c], idx, order=1, mode="nearest") for c in range(3)], -1)
    return out.reshape(tuple(shape) + (3,))


def cmd_validate(a):
    ui, u = load_nii(a.u_gt)
    ri, r = load_nii(a.u_ref)
    _, m = load_nii(a.mask)
    u = u.reshape(u.shape[:3] + (3,)).astype(np.float64)
    r = r.reshape(r.shape[:3] + (3,)).astype(np.float64)
    if m.shape[:3] != u.shape[:3]:
        die(f"{a.mask}: grid {m.shape} differs from {a.u_gt} {u.shape}")
    if r.shape != u.shape or not np.allclose(ri.affine, ui.affine, atol=1e-4):
        r = resample_field(ri, r, ui.affine, u.shape[:3])
    inside = m.reshape(m.shape[:3]) > 0.5
    e = np.linalg.norm(u - r, axis=-1)[inside]
    mag = np.linalg.norm(r, axis=-1)[inside]
    out = {"voxels": int(inside.sum()), "mean_error_mm": float(e.mean()), "median_error_mm": float(np.median(e)),
           "p95_error_mm": float(np.percentile(e, 95)), "max_error_mm": float(e.max()),
           "mean_reference_displacement_mm": float(mag.mean()), "max_reference_displacement_mm": float(mag.max()),
           "mean_error_identity_mm": float(mag.mean())}
    if a.detj:
        _, j = load_nii(a.detj)
        jj = j.reshape(j.shape[:3])[inside]
        out["min_detj"] = float(jj.min())
        out["max_detj"] = float(jj.max())
    if a.lm_prone and a.lm_supine:
        lp, ls = read_lm(a.lm_prone), read_lm(a.lm_supine)
        uf = u
        if a.u_full:  # the field before zeroing outside the volume (points on the skin)
            _, uf = load_nii(a.u_full)
            uf = uf.reshape(uf.shape[:3] + (3,)).astype(np.float64)
        comp = np.moveaxis(uf, -1, 0)
        for n in a.names:
            if n in lp and n in ls:
                d = [trilinear(comp[c], ui.affine, lp[n]) for c in range(3)]
                if any(x is None for x in d):
                    continue
                out[f"{n}_field_error_mm"] = float(np.linalg.norm(lp[n] + np.array(d) - ls[n]))
    if a.surface_pairs:  # NICP correspondences against the reference field at the prone points
        sp, ss = read_lm(a.surface_pairs[0]), read_lm(a.surface_pairs[1])
        _, r0 = load_nii(a.u_ref)
        r0 = np.moveaxis(r0.reshape(r0.shape[:3] + (3,)).astype(np.float64), -1, 0)
        errs = []
        for n, p in sp.items():
            d = [trilinear(r0[c], ri.affine, p) for c in range(3)]
            if n in ss and all(x is not None for x in d):
                errs.append(float(np.linalg.norm(p + np.array(d) - ss[n])))
        if errs:
            out["surface_correspondence_mean_mm"] = float(np.mean(errs))
            out["surface_correspondence_p95_mm"] = float(np.percentile(errs, 95))
    if a.attempts and os.path.exists(a.attempts):
        out["achieved"] = json.load(open(a.attempts)).get("achieved", {})
    if a.params and os.path.exists(a.params):
        out["params"] = json.load(open(a.params)).get("params", {})
    tmp = a.output + ".tmp"
    json.dump(out, open(tmp, "w"), indent=1)
    os.replace(tmp, a.output)


def fmt_params(p):
    if not isinstance(p, dict):
        return str(p)
    if "mu_pa" in p:
        return "mu %g Pa, skin x%g, tilt %g deg, %s%s" % (p["mu_pa"], p["skin_ratio"], p["tilt_deg"], p["boundary"],
                                                        " %g mm" % p["slide_mm"] if p["boundary"] == "sliding" else "")
    return ", ".join("%s %s" % kv for kv in p.items())


def cmd_status(a):
    """summary.md of a workflow folder: every case with its state (validated, recorded, failed)."""
    lines = ["# DVF dataset run", "", "| case | state | params | tumour (mm) | nipple (mm) | met | mean err (mm) | min det J |",
             "|" + " --- |" * 8]
    counts = {}
    for c in a.cases:
        v, rec = "validation/%s.json" % c, "records/%s.h5" % c
        row = [c, "", "", "", "", "", "", ""]
        if os.path.exists(v):
            d = json.load(open(v)); ach = d.get("achieved", {})
            row[1] = "validated"
            row[2] = fmt_params(d.get("params", ""))
            row[3:8] = ["%.2f" % ach.get("tumour_mm", float("nan")), "%.2f" % ach.get("nipple_mm", float("nan")),
                        "yes" if ach.get("met") else "NO", "%.2f" % d["mean_error_mm"], "%.3f" % d.get("min_detj", float("nan"))]
        elif os.path.exists(rec):
            row[1] = "recorded"
        else:
            failed = [l for l in ("logs/synth/%s.log" % c, "logs/gt/%s.log" % c, "logs/validate/%s.log" % c)
                      if os.path.exists(l) and os.path.getsize(l) > 0]
            msg = ""
            for l in failed:
                tail = [x for x in open(l).read().splitlines() if x.strip()]
                if tail:
                    msg = tail[-1].replace("|", "/")[:120]
            row[1] = ("FAILED: " + msg) if failed else "missing"
        counts[row[1].split(":")[0]] = counts.get(row[1].split(":")[0], 0) + 1
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", ", ".join("%s: %d" % kv for kv in sorted(counts.items()))]
    text = "\n".join(lines) + "\n"
    tmp = a.output + ".tmp"
    open(tmp, "w").write(text)
    os.replace(tmp, a.output)


def cmd_summary(a):
    rows = []
    for path in a.files:
        if not os.path.exists(path):
            rows.append((os.path.basename(path), None))
            continue
        rows.append((os.path.basename(path).replace(".json", ""), json.load(open(path))))
    lines = ["| case | params | tumour (mm) | nipple (mm) | tumour / nipple via U_GT vs FE (mm) | mean err in volume (mm) | "
             "p95 (mm) | max (mm) | mean \\|u_FE\\| (mm) | skin corr. err (mm) | min det J | attempts | met |",
             "|" + " --- |" * 13]
    vals = {"t": [], "n": [], "m": [], "j": []}
    for name, d in rows:
        if d is None:
            lines.append(f"| {name} | failed / missing |" + " |" * 11)
            continue
        ach = d.get("achieved", {})
        t, n = ach.get("tumour_mm", float("nan")), ach.get("nipple_mm", float("nan"))
        vals["t"].append(t); vals["n"].append(n); vals["m"].append(d["mean_error_mm"]); vals["j"].append(d.get("min_detj", float("nan")))
        lines.append("| %s | %s | %.2f | %.2f | %.2f / %.2f | %.2f | %.2f | %.2f | %.1f | %.2f | %.3f | %s | %s |" % (
            name, fmt_params(d.get("params", "")), t, n, d.get("tumour_field_error_mm", float("nan")),
            d.get("nipple_field_error_mm", float("nan")), d["mean_error_mm"], d["p95_error_mm"], d["max_error_mm"],
            d["mean_reference_displacement_mm"], d.get("surface_correspondence_mean_mm", float("nan")),
            d.get("min_detj", float("nan")), ach.get("attempts", "?"),
            "yes" if ach.get("met") else "NO"))
    if vals["m"]:
        lines.append("| **median** (min det J: min) | | %.2f | %.2f | | %.2f | | | | | %.3f | | |" % (
            np.median(vals["t"]), np.median(vals["n"]), np.median(vals["m"]), np.min(vals["j"])))
    text = "\n".join(lines) + "\n"
    if a.output == "-":
        sys.stdout.write(text)
    else:
        open(a.output, "w").write(text)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s = p.add_subparsers(dest="cmd", required=True)
    q = s.add_parser("open-skin"); q.add_argument("input"); q.add_argument("output")
    q = s.add_parser("base-points"); q.add_argument("skin"); q.add_argument("landmarks"); q.add_argument("output")
    q.add_argument("--centre", type=float, nargs=2, required=True); q.add_argument("--radii", type=float, nargs=2, required=True)
    q = s.add_parser("mesh-points"); q.add_argument("mesh"); q.add_argument("output")
    q.add_argument("--prefix", default="fixed"); q.add_argument("--every", type=int, default=1)
    q.add_argument("--displacement", type=float, nargs=3, default=[0, 0, 0])
    q.add_argument("--normals", help="also write the unit vertex normals (CSV name,nx,ny,nz) here")
    q = s.add_parser("pick"); q.add_argument("landmarks"); q.add_argument("output"); q.add_argument("names", nargs="+")
    q = s.add_parser("check-landmarks"); q.add_argument("prone"); q.add_argument("supine"); q.add_argument("names", nargs="+")
    q = s.add_parser("check-inside"); q.add_argument("volume"); q.add_argument("landmarks"); q.add_argument("name")
    q = s.add_parser("zero-outside"); q.add_argument("field"); q.add_argument("mask"); q.add_argument("output")
    q.add_argument("--detj")
    q = s.add_parser("validate")
    for k in ("--u-gt", "--u-ref", "--mask", "-o"):
        q.add_argument(k, required=True, dest=None if k != "-o" else "output")
    q.add_argument("--detj"); q.add_argument("--lm-prone"); q.add_argument("--lm-supine"); q.add_argument("--attempts")
    q.add_argument("--names", nargs="+", default=["tumour", "nipple"]); q.add_argument("--params")
    q.add_argument("--u-full"); q.add_argument("--surface-pairs", nargs=2)
    q = s.add_parser("status"); q.add_argument("--cases", nargs="+", required=True); q.add_argument("-o", dest="output", required=True)
    q = s.add_parser("summary"); q.add_argument("files", nargs="+"); q.add_argument("-o", dest="output", default="-")
    a = p.parse_args()
    {"open-skin": cmd_open_skin, "base-points": cmd_base_points, "mesh-points": cmd_mesh_points, "pick": cmd_pick,
     "check-landmarks": cmd_check_landmarks, "check-inside": cmd_check_inside, "zero-outside": cmd_zero_outside, "validate": cmd_validate, "status": cmd_status,
     "summary": cmd_summary}[a.cmd](a)


if __name__ == "__main__":
    main()
