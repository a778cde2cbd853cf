#!/usr/bin/env python3
"""Does a recovered FFD field snap to the moving grid? (bench-ffd phantom pairs; docs/register.md, session 12)

    ${REGFEM_PYTHON:-/usr/bin/python3} tests/bench/ffd_grid_snap.py PAIR_DIR FIELD [FIELD ...]

PAIR_DIR: a `bench-ffd prepare` directory (fixed, moving, u_true, breast mask); FIELD: u (mm RAS+,
NIfTI DISPVECT, F(x) = M(x + u(x))) on the fixed grid, or the word `truth`. Over the breast voxels
where |u_true| < 0.2 mm it maps x + u(x) into the moving image's voxel indices and prints, per axis,
the error's mean and SD (mm) and the histogram of the signed offset from the nearest moving voxel
centre in ten bins over [-0.5, 0.5) voxel (fractions). Snapping (the interpolation artefact of mutual
information: the moving image sampled on its own grid is as sharp as the fixed one, between its
voxels it is not) shows as a peak in the two middle bins, above the truth's. A spread without that
peak is error, not snapping: the mean distance from the grid alone falls with any error when the
truth lies halfway between moving voxels (a half-voxel-offset pair), so it is not printed.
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
still = np.linalg.norm(truth[i, j, k], axis=1) < 0.2
if not still.any():
    sys.exit(f'{d}: no breast voxel with |u_true| < 0.2 mm')
i, j, k = i[still], j[still], k[still]
world = (fixed.affine[:3, :3] @ np.vstack([i, j, k]) + fixed.affine[:3, 3:4]).T
to_moving = np.linalg.inv(moving.affine)
print(f'{d}: {len(i)} breast voxels with |u_true| < 0.2 mm; offset bins from -0.5 to 0.5 voxel')
for f in sys.argv[2:]:
    if f == 'truth':
        u = truth[i, j, k]
    else:
        field = np.asarray(nib.load(f).dataobj).squeeze()
        if field.shape != truth.shape:
            sys.exit(f'{f}: field shape {field.shape} differs from u_true {truth.shape}')
        u = field[i, j, k]
    q = (to_moving[:3, :3] @ (world + u).T + to_moving[:3, 3:4]).T
    offset = q - np.round(q)
    e = u - truth[i, j, k]
    print(f)
    for a in range(3):
        h, _ = np.histogram(offset[:, a], bins=10, range=(-0.5, 0.5))
        print(f'  {"xyz"[a]}: error mean {e[:, a].mean():+.3f} sd {e[:, a].std():.3f} mm; offsets',
              ' '.join(f'{v:.2f}' for v in h / h.sum()))
