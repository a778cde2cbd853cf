#!/usr/bin/env bash
# Bad inputs across the foundation tools (reg-warp, reg-convert, reg-info, reg-jacobian,
# reg-invert, reg-eval, reg-compose); bad_inputs_filters.sh covers the filter tools. The
# rule each case is held to is in lib/bad_case.bash.
# Usage: bad_inputs.sh BIN_DIR SCRATCH_DIR SOURCE_DIR
set -uo pipefail
BIN=$1 S=$2 SRC=$3
source "$SRC/tests/cli/lib/python.bash"
source "$SRC/tests/cli/lib/bad_case.bash"
bad_setup nii.gz csv ply txt

W=$BIN/reg-warp
bad truncated_nifti "truncated" nii.gz -- "$W" "$D/truncated.nii.gz" -t "$D/translate.txt" -o OUT
bad garbage_nifti "truncated\|corrupt\|not a" nii.gz -- "$BIN/reg-convert" "$D/garbage.nii" -o OUT
bad zero_spacing "spacing" nii.gz -- "$W" "$D/zero_spacing.nii.gz" -t "$D/translate.txt" -o OUT
bad negative_spacing "spacing" nii.gz -- "$BIN/reg-info" "$D/negative_spacing.nii.gz" --report OUT
bad negative_spacing_h5 "spacing" nii.gz -- "$BIN/reg-jacobian" "$D/negative_spacing.h5" -o OUT
bad nan_voxels "NaN" nii.gz -- "$W" "$D/nan_image.nii.gz" -t "$D/translate.txt" -o OUT
bad nan_field "NaN" nii.gz -- "$BIN/reg-invert" "$D/nan_field.nii.gz" -o OUT
bad mismatched_labels "same grid\|not on the grid" csv -- "$BIN/reg-eval" --labels-estimated "$D/labels_true.nii.gz" --labels-true "$D/labels_small.nii.gz" --report OUT
bad mismatched_mask "grid" nii.gz -- "$BIN/reg-jacobian" "$D/field.nii.gz" --mask "$D/labels_true.nii.gz" -o OUT
bad mismatched_fields "grid" csv -- "$BIN/reg-eval" --field "$D/field.nii.gz" --reference-field "$D/quadratic_field.nii.gz" --report OUT
bad empty_mask "empty" csv -- "$BIN/reg-eval" --field "$D/zero_field_labels_grid.nii.gz" --reference-field "$D/zero_field_labels_grid.nii.gz" --mask "$D/labels_empty_mask.nii.gz" --report OUT
bad nonmanifold_mesh "non-manifold" csv -- "$BIN/reg-eval" --labels-estimated "$D/labels_estimated.nii.gz" --labels-true "$D/labels_true.nii.gz" --skin-mesh "$D/nonmanifold.off" --tumour-label 6 --report OUT
bad degenerate_mesh "degenerate" csv -- "$BIN/reg-eval" --labels-estimated "$D/labels_estimated.nii.gz" --labels-true "$D/labels_true.nii.gz" --skin-mesh "$D/degenerate.off" --tumour-label 6 --report OUT
bad mesh_bad_index "vertex\|index\|refers" ply -- "$W" "$D/bad_index.off" -t "$D/translate.txt" -o OUT
bad malformed_fcsv "malformed.fcsv" csv -- "$W" "$D/malformed.fcsv" -t "$D/translate.txt" -o OUT
bad landmarks_outside_field "outside" csv -- "$W" "$D/landmarks_outside.csv" -t "$D/field.nii.gz" -o OUT
bad tumour_outside_skin_image "outside" csv -- "$BIN/reg-eval" --landmarks-estimated "$D/landmarks_outside.csv" --landmarks-true "$D/landmarks_outside.csv" --skin-label "$D/skin_label.nii.gz" --tumour-landmark far_away --report OUT
bad missing_file "no such file" nii.gz -- "$BIN/reg-compose" "$D/does_not_exist.nii.gz" "$D/field.nii.gz" -o OUT
bad missing_transform "no such file" nii.gz -- "$W" "$D/image.nii.gz" -t "$D/nope.txt" -o OUT
bad unknown_option "frobnicate" nii.gz -- "$BIN/reg-jacobian" "$D/field.nii.gz" -o OUT --frobnicate
bad unknown_interpolation "bicubic" nii.gz -- "$W" "$D/image.nii.gz" -t "$D/translate.txt" --interpolation bicubic -o OUT
bad unwritable_output "directory" nii.gz -- "$W" "$D/image.nii.gz" -t "$D/translate.txt" -o "$O/no/such/dir/out.nii.gz" --report OUT.json
bad singular_affine_inverse "singular" csv -- "$W" "$D/landmarks.csv" -t "$D/singular.txt" --invert -o OUT
bad field_as_image "displacement field" nii.gz -- "$BIN/reg-jacobian" "$D/image.nii.gz" -o OUT
bad wrong_output_kind "output must be" ply -- "$W" "$D/image.nii.gz" -t "$D/translate.txt" -o OUT
bad affine_only_compose "reference" nii.gz -- "$BIN/reg-compose" "$D/translate.txt" "$D/translate.txt" -o OUT
bad nothing_to_evaluate "nothing to evaluate" csv -- "$BIN/reg-eval" --report OUT
bad missing_partner "needed" csv -- "$BIN/reg-eval" --landmarks-estimated "$D/landmarks.csv" --report OUT
bad convert_kind_mismatch "cannot convert" ply -- "$BIN/reg-convert" "$D/landmarks.csv" -o OUT
bad missing_info_file "no such file" txt -- "$BIN/reg-info" "$D/absent.ply" --report OUT

echo "bad_inputs: $cases cases, $failures failed"
[ "$cases" -ge 15 ] || { echo "FAIL: fewer than 15 cases"; exit 1; }
[ "$failures" -eq 0 ]
