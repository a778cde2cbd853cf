"""mri2mri_prep.py: small preparation steps of pipelines/mri2mri.sh that are pure bookkeeping.

  mesh-labels LABELS OUT
      The two-region label image the FE mesh is built from (seed 000 §2.1: one mesh for the
      breast tissue, one for the pectoral muscle): fat, fibroglandular, skin and tumour (1, 2,
      3, 6) become region 1 (breast), the pectoral muscle (4) stays 4, everything else 0.
      The breast is mechanically homogeneous (θ_breast), so its internal interfaces need no
      mesh conformity and the mesh stays coarse.

  scene-env MESH_DIR VOLUNTEER_DIR FIBROGLANDULAR_FRACTION AXILLARY_SLIDE_MM BULK_RATIO
      Prints the scene constants of MESH_DIR/mesh.msh (sourced by mri2mri-scene.sh) and writes
      MESH_DIR/slide_nodes.json: the mesh nodes of the posterior muscle surface, i.e. the
      nodes of the mesh surface "interface_0_4" (muscle against the removed chest wall and the
      field-of-view cuts) that lie within 4 mm of the chest-wall cylinder of the phantom
      (radius R about (0, −R), axis z; phantom.json). The sliding is prescribed along the
      cylinder's tangent at the axillary edge of the field of view, rising linearly from 0 at
      the sternum (x = 0) to AXILLARY_SLIDE_MM there.
"""
import json
import math
import sys

import numpy as np


def read_msh(path):
    """Nodes (n×3, mm) and {physical surface name: set of 0-based node indices} of a Gmsh 2.2 file."""
    lines = open(path).read().split("\n")
    i = lines.index("$Nodes")
    n = int(lines[i + 1])
    nodes = np.array([[float(v) for v in ln.split()[1:4]] for ln in lines[i + 2:i + 2 + n]])
    names = {}
    if "$PhysicalNames" in lines:
        j = lines.index("$PhysicalNames")
        for ln in lines[j + 2:j + 2 + int(lines[j + 1])]:
            p = ln.split()
            names[int(p[1])] = p[2].strip('"')
    surfaces = {}
    k = lines.index("$Elements")
    for ln in lines[k + 2:k + 2 + int(lines[k + 1])]:
        p = [int(v) for v in ln.split()]
        if p[1] == 2:  # 3-node triangle: number, type, ntags, physical, elementary, nodes
            name = names.get(p[3], str(p[3]))
            surfaces.setdefault(name, set()).update(q - 1 for q in p[3 + p[2]:6 + p[2]])
    return nodes, surfaces


def mesh_labels(src, dst):
    import nibabel as nib
    img = nib.load(src)
    d = np.asarray(img.dataobj)
    out = np.zeros(d.shape, np.int16)
    out[np.isin(d, [1, 2, 3, 6])] = 1
    out[d == 4] = 4
    if not (out == 1).any() or not (out == 4).any():
        sys.exit(f"{src}: needs breast tissue (labels 1, 2, 3, 6) and pectoral muscle (4)")
    o = nib.Nifti1Image(out, img.affine)
    o.set_data_dtype(np.int16)
    nib.save(o, dst)


def scene_env(md, w, fgf, slide_mm, bulk_ratio):
    import nibabel as nib
    img = nib.load(w + "/phantom/prone.nii.gz")
    a = img.affine
    n = np.array(img.shape[:3])
    lo = a[:3, 3]
    hi = a[:3, 3] + np.diag(a[:3, :3]) * (n - 1)
    ph = json.load(open(w + "/phantom/phantom.json"))["params"]
    radius = ph["chest_wall_radius_mm"]
    nodes, surfaces = read_msh(md + "/mesh.msh")
    if "interface_0_4" not in surfaces:
        sys.exit(f"{md}/mesh.msh: no surface interface_0_4 (posterior pectoral muscle); has {sorted(surfaces)}")
    cand = np.array(sorted(surfaces["interface_0_4"]))
    r = np.hypot(nodes[cand, 0], nodes[cand, 1] + radius)
    slide = cand[np.abs(r - radius) < 4.0]
    if slide.size < 3:
        sys.exit(f"{md}/mesh.msh: only {slide.size} nodes of interface_0_4 lie on the chest wall")
    json.dump([int(v) for v in slide], open(md + "/slide_nodes.json", "w"))
    # Tangent of the chest wall (circle about (0, −R)) at the axillary edge, pointing lateral/posterior.
    ax = float(nodes[slide, 0].max())
    phi = math.asin(min(1.0, ax / radius))
    tx, ty = math.cos(phi), -math.sin(phi)
    # The field-of-view planes: mesh nodes on the image's outer voxel centres (tolerance 0.5 mm).
    print(f"BULK_RATIO={bulk_ratio}")
    print(f"BREAST_DENSITY={(1 - fgf) * 928 + fgf * 1035:.1f}")
    print(f"SLIDE_NODES={md}/slide_nodes.json")
    print(f"SLIDE_NODE_COUNT={slide.size}")
    print("STERNAL_X=0")
    print(f"AXILLARY_X={ax:.3f}")
    print(f"AXILLARY_SLIDE_X={slide_mm * tx:.4f}")
    print(f"AXILLARY_SLIDE_Y={slide_mm * ty:.4f}")
    print(f"MEDIAL_X={lo[0] + 0.5:.3f}")
    print(f"CAUDAL_Z={lo[2] + 0.5:.3f}")
    print(f"CRANIAL_Z={hi[2] - 0.5:.3f}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "mesh-labels":
        mesh_labels(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 7 and sys.argv[1] == "scene-env":
        scene_env(sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6]))
    else:
        sys.exit(__doc__)
