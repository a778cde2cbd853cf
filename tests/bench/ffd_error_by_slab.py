#!/usr/bin/env python3
"""Where the error of a recovered FFD field lies across the field of view (docs/register.md, session 17).

    ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_error_by_slab.py PAIR_DIR FIELD [SLABS]

PAIR_DIR: a `bench-ffd prepare` directory (u_true and the breast mask); FIELD: u (mm RAS+, NIfTI
DISPVECT) on the same grid. Prints the RMSE of FIELD - u_true inside the breast and its per-component
RMSE and mean, then, for each grid axis cut into SLABS (8) equal slabs: the breast's share of each
slab, the mean error vector and per-component RMSE there, and the mean true displacement. A mean
error that follows the truth's sign in the outer slabs is motion left unrecovered where the images
do not constrain it (the pairs whose borders move, `bench-ffd prepare --global-bump`).
"""
import sys

import nibabel as nib
import numpy as np

if len(sys.argv) not in (3, 4):
    sys.exit(__doc__)
d, f = sys.argv[1], sys.argv[2]
slabs = int(sys.argv[3]) if len(sys.argv) == 4 else 8
u = np.asarray(nib.load(f).dataobj).squeeze()
t = np.asarray(nib.load(d + '/u_true.nii.gz').dataobj).squeeze()
if u.shape != t.shape:
    sys.exit(f'{f}: field shape {u.shape} differs from u_true {t.shape}')
br = np.asarray(nib.load(d + '/breast.nii.gz').dataobj) > 0
e = u - t
def fmt(v, sign='+'):
    return '(' + ', '.join(f'{x:{sign}.2f}' for x in v) + ')'


print('rmse', round(float(np.sqrt((e[br] ** 2).sum(-1).mean())), 4))
print('component rmse x y z', fmt(np.sqrt((e[br] ** 2).mean(0)), ''), 'mean error', fmt(e[br].mean(0)))
for axis in range(3):
    print(f'slabs along grid axis {axis} (index 0 first): share of the breast, mean error, component rmse, mean truth')
    edges = np.linspace(0, br.shape[axis], slabs + 1).astype(int)
    for k in range(slabs):
        cut = [slice(None)] * 3
        cut[axis] = slice(edges[k], edges[k + 1])
        m = br[tuple(cut)]
        if not m.any():
            print(f'  {k}: no breast voxel')
            continue
        ee, tt = e[tuple(cut)][m], t[tuple(cut)][m]
        share, mean, rms = m.sum() / br.sum() * 100, fmt(ee.mean(0)), fmt(np.sqrt((ee ** 2).mean(0)), '')
        print(f'  {k}: {share:4.1f} %  error {mean}  rmse {rms}  truth {fmt(tt.mean(0))}')
