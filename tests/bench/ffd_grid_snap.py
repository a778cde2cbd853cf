#!/usr/bin/env python3
"""Grid snapping of a recovered FFD field on a bench-ffd phantom pair (docs/register.md, sessions 8 and 12).

    ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_grid_snap.py PAIR_DIR FIELD [FIELD ...]

PAIR_DIR: a `bench-ffd prepare` directory (fixed, moving, u_true, breast mask); FIELD: u (mm RAS+,
NIfTI DISPVECT, F(x) = M(x + u(x))) on the fixed grid, or the word `truth`. For every breast voxel x
it maps x + u(x) into the moving image's voxel indices and prints the mean distance from the nearest
moving voxel centre per axis (voxels: 0 = on a moving voxel centre, 0.5 = halfway, 0.25 = no
preference), over the breast and over its voxels where |u_true| < 0.2 mm. On a pair whose moving grid
is shifted by half a voxel the truth is near 0.5 where the motion is small; a field well below the
truth there has snapped towards the moving grid (the interpolation artefact of mutual information:
the moving image sampled on its own grid is as sharp as the fixed one, between its voxels it is not).
"""
import sys

import nibabel as nib
import numpy as np

if len(sys.argv) < 3:
    sys.exit(__doc__)
d = sys.argv[1]
fixed = nib.load(d + '/fixed.nii.gz')
moving = nib.load(d + '/moving.nii.gz')
truth = np.asarray(nib.load(d + '/u_true.nii.gz').dataobj).squeeze()
breast = np.asarray(nib.load(d + '/breast.nii.gz').dataobj) > 0
i, j, k = np.nonzero(breast)
world = (fixed.affine[:3, :3] @ np.vstack([i, j, k]) + fixed.affine[:3, 3:4]).T
to_moving = np.linalg.inv(moving.affine)
still = np.linalg.norm(truth[i, j, k], axis=1) < 0.2
for f in sys.argv[2:]:
    if f == 'truth':
        u = truth[i, j, k]
    else:
        field = np.asarray(nib.load(f).dataobj).squeeze()
        if field.shape != truth.shape:
            sys.exit(f'{f}: field shape {field.shape} differs from u_true {truth.shape}')
        u = field[i, j, k]
    q = (to_moving[:3, :3] @ (world + u).T + to_moving[:3, 3:4]).T
    dist = np.abs(q - np.round(q))
    line = f'{f}: mean distance from the moving grid (x y z voxels): breast {dist.mean(0).round(3)}'
    if still.any():
        line += f', where |u_true| < 0.2 mm ({still.sum()} voxels) {dist[still].mean(0).round(3)}'
    print(line)
