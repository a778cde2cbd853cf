#!/usr/bin/env python3
"""Where the error of a recovered FFD field lies on a bench-ffd phantom pair (docs/register.md, session 5).

    ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_error_by_depth.py PAIR_DIR FIELD

PAIR_DIR: a `bench-ffd prepare` directory (u_true, breast and body masks); FIELD: u (mm RAS+, NIfTI
DISPVECT) on the same grid. Prints the RMSE of FIELD - u_true inside the breast, then by depth below
the skin (distance to the body's boundary, mm): RMSE, mean error vector (x, y, z mm) and the share of
the squared error, and the per-component RMSE.
"""
import sys

import nibabel as nib
import numpy as np
from scipy import ndimage

if len(sys.argv) != 3:
    sys.exit(__doc__)
d, f = sys.argv[1], sys.argv[2]
u = np.asarray(nib.load(f).dataobj).squeeze()
t = np.asarray(nib.load(d + '/u_true.nii.gz').dataobj).squeeze()
if u.shape != t.shape:
    sys.exit(f'{f}: field shape {u.shape} differs from u_true {t.shape}')
br = np.asarray(nib.load(d + '/breast.nii.gz').dataobj) > 0
body = np.asarray(nib.load(d + '/body.nii.gz').dataobj) > 0
vox = nib.load(d + '/breast.nii.gz').header.get_zooms()[:3]
depth = ndimage.distance_transform_edt(body, sampling=vox)
e = u - t
n = np.linalg.norm(e, axis=-1)
print('rmse', round(float(np.sqrt((n[br] ** 2).mean())), 4))
for a, b in [(0, 3), (3, 6), (6, 10), (10, 20), (20, 40), (40, 99)]:
    m = br & (depth >= a) & (depth < b)
    if m.sum():
        print(f'depth {a}-{b} mm: n={m.sum()} rmse {np.sqrt((n[m] ** 2).mean()):.3f} '
              f'mean err vec {e[m].mean(0).round(3)} share {((n[m] ** 2).sum() / (n[br] ** 2).sum()):.2f}')
for c in range(3):
    print('component', 'xyz'[c], 'rmse', np.sqrt((e[..., c][br] ** 2).mean()).round(3))
