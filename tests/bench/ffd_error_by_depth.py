#!/usr/bin/env python3
# Where a recovered FFD field's error lies on an analytic phantom pair (bench-ffd prepare DIR):
# RMSE inside the breast by depth below the skin (distance to the body surface, mm), the mean error
# vector per depth band, and the per-component RMSE.
#   ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_error_by_depth.py PAIR_DIR FIELD.nii.gz
import sys

import nibabel as nib
import numpy as np
from scipy import ndimage

d, f = sys.argv[1], sys.argv[2]
u = np.asarray(nib.load(f).dataobj).squeeze()
t = np.asarray(nib.load(d + '/u_true.nii.gz').dataobj).squeeze()
br = np.asarray(nib.load(d + '/breast.nii.gz').dataobj) > 0
body = np.asarray(nib.load(d + '/body.nii.gz').dataobj) > 0
vox = nib.load(d + '/breast.nii.gz').header.get_zooms()[:3]
depth = ndimage.distance_transform_edt(body, sampling=vox)
e = u - t
n = np.linalg.norm(e, axis=-1)
print(f'rmse {np.sqrt((n[br] ** 2).mean()):.4f} mm')
for a, b in [(0, 3), (3, 6), (6, 10), (10, 20), (20, 40), (40, 99)]:
    m = br & (depth >= a) & (depth < b)
    if m.sum():
        print(f'depth {a}-{b} mm: n={m.sum()} rmse {np.sqrt((n[m] ** 2).mean()):.3f} mean error {e[m].mean(0).round(3)} '
              f'share {((n[m] ** 2).sum() / (n[br] ** 2).sum()):.2f}')
for c in range(3):
    print(f'component {c} rmse {np.sqrt((e[..., c][br] ** 2).mean()):.3f}')
