#!/usr/bin/env bash
# reg-affine and reg-ffd on a small synthetic pair: outputs, conventions, clear errors.
set -euo pipefail
bin="$1"; scratch="$2"
rm -rf "$scratch"; mkdir -p "$scratch"
cd "$scratch"
# The Debian python carries numpy + nibabel (python3-nibabel); a pyenv shim on PATH may not.
PY=python3
if [ -x /usr/bin/python3 ] && /usr/bin/python3 -c "import numpy, nibabel" 2>/dev/null; then PY=/usr/bin/python3; fi
"$PY" - <<'PY'
import numpy as np, nibabel as nib
n = 32
rng = np.random.default_rng(3)
ax = (np.arange(n) - (n - 1) / 2) * 2.0          # 2 mm voxels, centred
X, Y, Z = np.meshgrid(ax, ax, ax, indexing='ij')
c = rng.uniform(-22, 22, (120, 3)); s = rng.uniform(2.5, 5.5, 120); a = rng.uniform(0.5, 1.5, 120)
def tex(x, y, z):
    v = np.zeros_like(x)
    for k in range(len(s)):
        v += a[k] * np.exp(-((x - c[k, 0])**2 + (y - c[k, 1])**2 + (z - c[k, 2])**2) / (2 * s[k]**2))
    return v
aff = np.diag([2.0, 2.0, 2.0, 1.0]); aff[:3, 3] = ax[0]
ux = 2.0 * np.sin(2 * np.pi * Y / 60)               # known field, F(x) = M(x + u(x))
nib.save(nib.Nifti1Image(tex(X + ux + 1.5, Y, Z).astype(np.float32), aff), 'fixed.nii.gz')
nib.save(nib.Nifti1Image(tex(X, Y, Z).astype(np.float32), aff), 'moving.nii.gz')
nib.save(nib.Nifti1Image(np.full((n, n, n), 7, np.float32), aff), 'constant.nii.gz')
nib.save(nib.Nifti1Image(np.zeros((n, n, n), np.uint8), aff), 'empty_mask.nii.gz')
far = aff.copy(); far[0, 3] += 500
nib.save(nib.Nifti1Image(tex(X, Y, Z).astype(np.float32), far), 'far.nii.gz')
np.save('ux.npy', ux)
PY
"$bin/reg-affine" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-transform A.txt --rigid \
  --levels 2 --report affine.json
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U.nii.gz --output-image W.nii.gz \
  --output-transform C.nii.gz --init A.txt --spacing 10 --levels 2 --max-iterations 30 --threads 2 --report ffd.json
"$PY" - <<'PY'
import json, numpy as np, nibabel as nib
A = np.loadtxt('A.txt')
assert abs(A[0, 3] - 1.5) < 0.6, A                 # the mean x shift of the pair
u = nib.load('U.nii.gz')
assert u.header['intent_code'] == 1006 and u.shape == (32, 32, 32, 1, 3), (u.header['intent_code'], u.shape)
d = np.asarray(u.dataobj)[:, :, :, 0, :]
ux = np.load('ux.npy') + 1.5
inner = (slice(6, 26),) * 3
err = np.sqrt(np.mean((d[inner + (0,)] - ux[inner])**2 + d[inner + (1,)]**2 + d[inner + (2,)]**2))
assert err < 0.5, err
r = json.load(open('ffd.json'))
assert r['tool'] == 'reg-ffd'
det = r['registration']['details']
assert det['jacobian_min'] > 0 and det['folded_fraction'] == 0, det
assert len(det['levels']) == 2 and 'nmi_after' in det['levels'][0]
w = np.asarray(nib.load('W.nii.gz').dataobj); f = np.asarray(nib.load('fixed.nii.gz').dataobj)
assert np.abs(w - f)[inner].mean() < 0.1 * np.abs(f[inner]).mean()
print('field RMSE', err)
PY
# Clear one-line errors, non-zero exit, no partial output.
expect_fail() {
  local pattern="$1"; shift
  if "$@" 2> err.txt; then echo "expected failure: $*"; exit 1; fi
  grep -q "$pattern" err.txt || { echo "message lacks '$pattern':"; cat err.txt; exit 1; }
  [ "$(wc -l < err.txt)" -eq 1 ] || { echo "not one line:"; cat err.txt; exit 1; }
}
expect_fail "constant" "$bin/reg-ffd" --quiet --fixed constant.nii.gz --moving moving.nii.gz --output-field bad.nii.gz
expect_fail "empty" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --fixed-mask empty_mask.nii.gz --output-field bad.nii.gz
expect_fail "do not overlap" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving far.nii.gz --output-field bad.nii.gz
expect_fail "do not overlap" "$bin/reg-affine" --quiet --fixed fixed.nii.gz --moving far.nii.gz --output-transform bad.tfm
expect_fail "max_samples_per_control_point" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --max-samples-per-control-point -1 --output-field bad.nii.gz
expect_fail "sample_gradient_weight" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --sample-gradient-weight -1 --output-field bad.nii.gz
expect_fail "clip percentiles" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --clip-percentiles 60 40 --output-field bad.nii.gz
# --clip-percentiles reaches the registration (the report) and --overlap auto resolves to fixed-domain with
# margin 2 on one grid (session 13).
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U2.nii.gz --spacing 10 --levels 1 \
  --max-iterations 2 --clip-percentiles 0 100 --max-samples-per-control-point 4 --report ffd2.json
# --bins is the finest level's, --coarse-bins caps the others (the report's per-level bins);
# --sample-gradient-weight reaches the report (default 0.3); a given --overlap-margin wins over the grids' one.
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U3.nii.gz --spacing 10 --levels 2 \
  --max-iterations 2 --bins 96 --coarse-bins 40 --sample-gradient-weight 2 --overlap-margin 1 --report ffd3.json
"$PY" -c "import json; d = json.load(open('ffd3.json'))['registration']['details']; assert d['bins'] == 96 and d['coarse_bins'] == 40, d; assert [l['bins'] for l in d['levels']] == [40, 96], d['levels']; assert d['sample_gradient_weight'] == 2, d; assert d['overlap_margin'] == 1 and d['overlap_margin_given'], d; assert all(l['stop_reason'] in ('iteration cap', 'relative decrease', 'no descent', 'zero gradient') and (l['stop_reason'] == 'iteration cap') != l['converged'] for l in d['levels']), d['levels']"
expect_fail "coarse-bins" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --coarse-bins 4 --output-field bad.nii.gz
"$PY" -c "import json; d = json.load(open('ffd2.json'))['registration']['details']; assert d['clip_percentiles'] == [0, 100], d['clip_percentiles']; assert d['overlap'] == 'auto' and d['overlap_applied'] == 'fixed-domain' and d['overlap_margin'] == 2 and d['congruent_grids'], d; assert d['max_samples_per_control_point'] == 4, d; assert d['sample_gradient_weight'] == 0.3, d; l = d['levels'][0]; assert l['samples_before_overlap'] <= 1.1 * 4 * l['control_points'], l"
# --preset quick sets its three values where the options are not given; given ones win.
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U4.nii.gz --levels 1 \
  --max-iterations 2 --preset quick --report ffd4.json
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U5.nii.gz --levels 1 \
  --max-iterations 2 --preset quick --sample-gradient-weight 0.5 --max-samples-per-control-point 8 --spacing-floor 3 \
  --min-step-fraction 0.001 --smoothing 1.5 --report ffd5.json
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U6.nii.gz --levels 1 \
  --max-iterations 2 --same-contrast no --report ffd6.json
# Without --quiet the contrast test's verdict is one note on stderr.
"$bin/reg-ffd" --fixed fixed.nii.gz --moving moving.nii.gz --output-field U7.nii.gz --levels 1 --max-iterations 1 2> ffd7.err
grep -q "contrast test: monotone (increasing).*; smoothing 1 1 1 mm" ffd7.err || { echo "no contrast note:"; cat ffd7.err; exit 1; }
expect_fail "same-contrast" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --same-contrast maybe --output-field bad.nii.gz
"$PY" - <<'PY'
import json
r = json.load(open('ffd4.json')); d = r['registration']['details']
assert r['preset'] == 'quick', r['preset']
assert d['max_samples_per_control_point'] == 32 and d['sample_gradient_weight'] == 1, d
assert d['spacing_floor_coarsest_voxels'] == 2 and 'at least 2 coarsest' in d['spacing_rule'], d['spacing_rule']
assert d['spacing_mm'] == 10, d['spacing_mm']          # 2 mm voxels: 5 voxels, under the 10 mm ceiling
r = json.load(open('ffd5.json')); d = r['registration']['details']
assert d['max_samples_per_control_point'] == 8 and d['sample_gradient_weight'] == 0.5, d
assert d['spacing_floor_coarsest_voxels'] == 3 and d['spacing_mm'] == 10, d
assert d['min_step_fraction'] == 0.001 and d['max_step_voxels'] == 1, d
assert d['smoothing_mm'] == [1.5] * 3 and d['smoothing_moving_mm'] == [1.5] * 3 and d['smoothing_rule'] == 'given (mm)', d
d4 = json.load(open('ffd4.json'))['registration']['details']
# One grid, one contrast (measured): half a voxel (2 mm) along each axis (session 16).
assert d4['smoothing_mm'] == [1, 1, 1] and 'one contrast as measured' in d4['smoothing_rule'], d4
assert d4['same_contrast'] == 'auto' and d4['contrast_relation']['monotone'] and d4['contrast_relation']['direction'] == 1, d4
d6 = json.load(open('ffd6.json'))['registration']['details']
assert d6['smoothing_mm'] == [0, 0, 0] and 'one grid' in d6['smoothing_rule'] and d6['contrast_relation'] is None, d6
assert d6['same_contrast'] == 'no', d6
assert json.load(open('ffd4.json'))['registration']['details']['min_step_fraction'] == 0.01
d = json.load(open('ffd2.json'))
# --preset auto (the default): under a million fixed voxels it applies the default's values.
assert d['preset'] == 'auto' and d['preset_applied'] == 'default' and d['fixed_voxels'] < 1000000, d
assert d['registration']['details']['spacing_floor_coarsest_voxels'] == 0, d
q = json.load(open('ffd4.json'))
assert q['preset_applied'] == 'quick' and q['fixed_voxels'] == d['fixed_voxels'], q   # named: applied as named
PY
# --affine-first (session 17): the affine stage runs inside reg-ffd from --init A.txt (affine) or none; its
# model, matrix and registration are in the report, its result in the field; a field as --init is refused.
"$bin/reg-ffd" --fixed fixed.nii.gz --moving moving.nii.gz --output-field U8.nii.gz --levels 1 --max-iterations 5 \
  --affine-first affine --report ffd8.json 2> ffd8.err
grep -q "affine first (affine): .* mm at the fixed image's centre" ffd8.err || { echo "no affine-first note:"; cat ffd8.err; exit 1; }
"$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --output-field U9.nii.gz --levels 1 --max-iterations 5 \
  --affine-first rigid --init A.txt --report ffd9.json
"$PY" - <<'PY'
import json, numpy as np, nibabel as nib
for name, model in (('ffd8.json', 'affine'), ('ffd9.json', 'rigid')):
    d = json.load(open(name))['registration']['details']
    a = d['affine']
    assert d['affine_first'] == model and a['model'] == model and a['registration']['filter'] == model + '-registration', d
    m = np.array(a['matrix_ras'])
    assert abs(m[0, 3] - 1.5) < 0.6, m                 # the pair's mean x shift, as reg-affine finds it
    if model == 'rigid':
        R = m[:3, :3]; assert np.abs(R.T @ R - np.eye(3)).max() < 1e-9, R
u = np.asarray(nib.load('U8.nii.gz').dataobj)[:, :, :, 0, :]
assert abs(u[6:26, 6:26, 6:26, 0].mean() - 1.5) < 0.6, u[..., 0].mean()   # the field includes the stage
assert json.load(open('ffd4.json'))['registration']['details']['affine_first'] == 'none'
assert json.load(open('ffd4.json'))['registration']['details']['affine'] is None
PY
expect_fail "affine first" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --init U2.nii.gz --affine-first rigid --output-field bad.nii.gz
expect_fail "affine-first" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --affine-first similarity --output-field bad.nii.gz
expect_fail "affine first" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving constant.nii.gz --affine-first affine --output-field bad.nii.gz
expect_fail "preset" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --preset fast --output-field bad.nii.gz
expect_fail "smoothing" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --smoothing -1 --output-field bad.nii.gz
expect_fail "min-step-fraction" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --min-step-fraction 0 --output-field bad.nii.gz
expect_fail "spacing-floor" "$bin/reg-ffd" --quiet --fixed fixed.nii.gz --moving moving.nii.gz --spacing-floor -1 --output-field bad.nii.gz
[ ! -e bad.nii.gz ] && [ ! -e bad.tfm ] || { echo "partial output left behind"; exit 1; }
echo ok
