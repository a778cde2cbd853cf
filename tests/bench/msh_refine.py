#!/usr/bin/env python3
"""Uniform (red) refinement of a Gmsh 2.2 tet mesh: every 4-node tet becomes 8 (Bey 1995: the
4 corner tets and the inner octahedron cut along its shortest diagonal), every boundary
triangle 4; new nodes at the straight-edge midpoints (appended after the input nodes, which
keep their numbers), element tags (physical region / surface) and $PhysicalNames kept.
The refined mesh has the geometry of the input exactly (nested meshes): the mesh-convergence
bench (fem-convergence.sh, cell "14r1") uses it to separate the element's discretisation
error from the geometry changes between CGAL meshes of different sizes. The refined mesh's
nodes are those of the input's tet10 (corners + midpoints), so tet4 on it and tet10 on the
input share their DOFs.
    msh_refine.py IN.msh OUT.msh
"""
import sys

import numpy as np


def main(src, dst):
    lines = open(src).read().split("\n")
    i = lines.index("$Nodes")
    n = int(lines[i + 1])
    nodes = [[float(v) for v in ln.split()[1:4]] for ln in lines[i + 2:i + 2 + n]]
    k = lines.index("$Elements")
    elems = [[int(v) for v in ln.split()] for ln in lines[k + 2:k + 2 + int(lines[k + 1])]]
    mid = {}

    def m(a, b):  # 1-based node numbers
        key = (min(a, b), max(a, b))
        if key not in mid:
            nodes.append([(x + y) / 2 for x, y in zip(nodes[a - 1], nodes[b - 1])])
            mid[key] = len(nodes)
        return mid[key]

    def vol(t):
        p = np.array([nodes[v - 1] for v in t])
        return np.linalg.det((p[1:] - p[0]).T)

    out = []
    for e in elems:
        typ, nt = e[1], e[2]
        tags, v = e[3:3 + nt], e[3 + nt:]
        if typ == 4:
            a, b, c, d = v
            ab, ac, ad, bc, bd, cd = m(a, b), m(a, c), m(a, d), m(b, c), m(b, d), m(c, d)
            kids = [[a, ab, ac, ad], [ab, b, bc, bd], [ac, bc, c, cd], [ad, bd, cd, d]]
            # Inner octahedron ab ac ad bc bd cd: cut along the shortest of its three diagonals.
            diag = [(ab, cd), (ac, bd), (ad, bc)]
            lens = [np.linalg.norm(np.subtract(nodes[p - 1], nodes[q - 1])) for p, q in diag]
            p, q = diag[int(np.argmin(lens))]
            ring = {(ab, cd): [ac, bc, bd, ad], (ac, bd): [ab, bc, cd, ad], (ad, bc): [ab, bd, cd, ac]}[(p, q)]
            for r in range(4):
                kids.append([p, q, ring[r], ring[(r + 1) % 4]])
            for t in kids:
                if vol(t) < 0:
                    t[2], t[3] = t[3], t[2]
                out.append((4, tags, t))
        elif typ == 2:
            a, b, c = v
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            for t in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]):
                out.append((2, tags, t))
        else:
            sys.exit(f"{src}: element type {typ} is not a triangle or a 4-node tet")
    head = lines[:i]
    body = ["$Nodes", str(len(nodes))] + [f"{j + 1} {x!r} {y!r} {z!r}" for j, (x, y, z) in enumerate(nodes)]
    body += ["$EndNodes", "$Elements", str(len(out))]
    body += [" ".join(str(x) for x in [j + 1, typ, len(tags)] + tags + t) for j, (typ, tags, t) in enumerate(out)]
    body += ["$EndElements", ""]
    open(dst, "w").write("\n".join(head + body))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
