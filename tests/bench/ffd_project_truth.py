#!/usr/bin/env python3
# The true field of an analytic phantom pair (bench-ffd prepare DIR) projected onto reg-ffd's finest
# B-spline lattice (spacing H mm, refined from H·2^(LEVELS−1) as reg-ffd builds it): regularised
# least squares  min mean_voxels |B c − u_true|² + LAM·BE(c)  (BE as in ffd_registration.cpp: mean
# over interior control points of Σ_ij |∂²u/∂x_i∂x_j|², mm⁻²). Prints the representation error inside
# the breast and BE(c); writes the projected field (rasterised on the fixed grid, DISPVECT) to OUT.
# Evaluate the data term there with `reg-ffd --init OUT --levels 1 --max-iterations 0 --report R`
# (nmi_before), and compare −NMI + bending·BE with a run's finest-level energy_after.
#   ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_project_truth.py DIR H LEVELS OUT.nii.gz [LAM=0.01]
# Slow (minutes: a sparse system of 3 x ~21k unknowns at 10 mm, solved by preconditioned CG).
import math
import sys

import nibabel as nib
import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spl

d, h, levels, out = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
lam = float(sys.argv[5]) if len(sys.argv) > 5 else 0.01
img = nib.load(d + '/u_true.nii.gz')
u = np.asarray(img.dataobj).squeeze().astype(np.float64)
sp = np.array(img.header.get_zooms()[:3])
shp = u.shape[:3]
br = np.asarray(nib.load(d + '/breast.nii.gz').dataobj) > 0
hc = h * 2 ** (levels - 1)


def bspline(t):
    f = np.floor(t)
    s = t - f
    mf = 1 - s
    return f.astype(int), np.stack([mf ** 3 / 6, (3 * s ** 3 - 6 * s ** 2 + 4) / 6,
                                    (-3 * s ** 3 + 3 * s ** 2 + 3 * s + 1) / 6, s ** 3 / 6], -1)


Bs, nl = [], []
for ax in range(3):
    n = int(math.ceil((shp[ax] - 1) * sp[ax] / hc - 1e-9)) + 3
    for _ in range(levels - 1):
        n = 2 * n - 1          # BSplineTransform::refined
    t = (np.arange(shp[ax]) * sp[ax] + h) / h   # the lattice starts one node before the first voxel
    f, w = bspline(t)
    B = np.zeros((shp[ax], n))
    for a in range(4):
        B[np.arange(shp[ax]), f - 1 + a] += w[:, a]
    Bs.append(B)
    nl.append(n)


def kron3(mx, my, mz):  # x fastest
    return sps.kron(sps.csr_matrix(mz), sps.kron(sps.csr_matrix(my), sps.csr_matrix(mx))).tocsr()


k0 = np.array([1 / 6, 4 / 6, 1 / 6])
k1 = np.array([-0.5, 0, 0.5]) / h
k2 = np.array([1, -2, 1]) / h ** 2
orders = [((k2, k0, k0), 1), ((k0, k2, k0), 1), ((k0, k0, k2), 1), ((k1, k1, k0), 2), ((k1, k0, k1), 2), ((k0, k1, k1), 2)]


def stencil(n, k):
    M = np.zeros((n - 2, n))
    for i in range(n - 2):
        M[i, i:i + 3] = k
    return M


nint = np.prod([n - 2 for n in nl])
nvox = np.prod(shp)
R = None
for ks, wgt in orders:
    A = kron3(*[stencil(nl[i], ks[i]) for i in range(3)])
    R = (wgt / nint) * (A.T @ A) if R is None else R + (wgt / nint) * (A.T @ A)
M = (kron3(*[B.T @ B for B in Bs]) / nvox + lam * R).tocsr()
diag = M.diagonal()
C = np.zeros(tuple(nl) + (3,))
up = np.zeros_like(u)
for comp in range(3):
    rhs = np.einsum('ia,jb,kc,ijk->abc', Bs[0], Bs[1], Bs[2], u[..., comp]) / nvox
    c, _ = spl.cg(M, rhs.reshape(-1, order='F'), tol=1e-10, maxiter=5000,
                  M=spl.LinearOperator(M.shape, matvec=lambda v: v / diag))
    C[..., comp] = c.reshape(nl, order='F')
    up[..., comp] = np.einsum('ia,jb,kc,abc->ijk', Bs[0], Bs[1], Bs[2], C[..., comp])


def bending(C):
    def apply(c, ks):
        r = c
        for ax, k in enumerate(ks):
            n = r.shape[ax]
            sl = lambda a, b: tuple(slice(a, b) if i == ax else slice(None) for i in range(r.ndim))
            r = k[0] * r[sl(0, n - 2)] + k[1] * r[sl(1, n - 1)] + k[2] * r[sl(2, n)]
        return r
    return sum(wgt * (apply(C, ks) ** 2).sum() for ks, wgt in orders) / nint


e = np.linalg.norm(up - u, axis=-1)
print(f'spacing {h} mm, lattice {nl}, lambda {lam:g}: representation RMSE in the breast {np.sqrt((e[br] ** 2).mean()):.4f} mm '
      f'(max {e[br].max():.3f}), BE {bending(C):.4e} mm^-2')
nib.save(nib.Nifti1Image(up.reshape(shp + (1, 3)).astype(np.float32), img.affine, img.header), out)
