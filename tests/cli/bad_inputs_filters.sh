#!/usr/bin/env bash
# Bad inputs across the filter tools (SDF, meshing, FE warp, registration, surface,
# LDDMM, synthesis, decomposition, pictures). Each case is held to the rule in
# lib/bad_case.bash: one line naming the problem, a non-zero exit, no output file,
# an existing output untouched.
# Usage: bad_inputs_filters.sh BIN_DIR SCRATCH_DIR SOURCE_DIR
set -uo pipefail
BIN=$1 S=$2 SRC=$3
source "$SRC/tests/cli/lib/python.bash"
source "$SRC/tests/cli/lib/bad_case.bash"
bad_setup nii.gz csv ply txt md vtu png
printf 'name,x,y,z\nnipple,0,0,0\nnipple,0,0,0\n' > "$D/duplicate_names.csv"
printf 'name,weight\nnipple,-3\n' > "$D/negative_weight.csv"
printf 'name,x,y,z\nsomething_else,1,2,3\n' > "$D/other_names.csv"
printf 'ply\nformat ascii 1.0\nelement vertex 3\n' > "$D/truncated.ply"
: > "$D/empty.off"
Q=--quiet

# Distance fields and surfaces.
bad sdf_truncated_mask "truncated" nii.gz -- "$BIN/reg-sdf" "$D/truncated.nii.gz" -o OUT
bad sdf_nan_mask "NaN" nii.gz -- "$BIN/reg-sdf" "$D/nan_image.nii.gz" -o OUT
bad sdf_empty_mask "no voxel is inside" nii.gz -- "$BIN/reg-sdf" "$D/labels_empty_mask.nii.gz" -o OUT
bad sdf_bad_face_index "out of range" nii.gz -- "$BIN/reg-sdf" "$D/bad_index.off" -o OUT
bad sdf_truncated_ply "truncated.ply" nii.gz -- "$BIN/reg-sdf" "$D/truncated.ply" -o OUT
bad sdf_empty_mesh "empty.off" nii.gz -- "$BIN/reg-sdf" "$D/empty.off" -o OUT
bad sdf_zero_spacing_reference "spacing" nii.gz -- "$BIN/reg-sdf" "$D/tet_surface.off" --reference "$D/zero_spacing.nii.gz" -o OUT
bad voxelize_not_a_mesh "unknown triangle mesh format" nii.gz -- "$BIN/reg-voxelize" "$D/garbage.nii" -o OUT
bad surface_empty_mask "nothing is inside" ply -- "$BIN/reg-surface" "$D/labels_empty_mask.nii.gz" -o OUT
bad surface_nan_image "NaN" ply -- "$BIN/reg-surface" "$D/nan_image.nii.gz" --iso 0.5 -o OUT

# Meshing and the FE warp.
bad mesh_open_surface "not closed" vtu -- "$BIN/fem-mesh" $Q "$D/nonmanifold.off" -o OUT
bad mesh_empty_labels "nothing to mesh" vtu -- "$BIN/fem-mesh" $Q "$D/labels_empty_mask.nii.gz" -o OUT
bad mesh_truncated_image "truncated" vtu -- "$BIN/fem-mesh" $Q "$D/truncated.nii.gz" -o OUT
bad fewarp_surface_as_mesh "tet mesh format" nii.gz -- "$BIN/fem-warp" --mesh "$D/tet_surface.off" --prone-grid "$D/image.nii.gz" --output-forward OUT
bad fewarp_no_displacement "displacement" nii.gz -- "$BIN/fem-warp" --mesh "$D/cube.msh" --prone-grid "$D/image.nii.gz" --output-forward OUT

# Registration.
bad affine_nan_moving "NaN" txt -- "$BIN/reg-affine" --fixed "$D/image.nii.gz" --moving "$D/nan_image.nii.gz" --output-transform OUT
bad affine_empty_mask "empty" txt -- "$BIN/reg-affine" --fixed "$D/image.nii.gz" --moving "$D/image.nii.gz" --fixed-mask "$D/labels_empty_mask.nii.gz" --output-transform OUT
bad ffd_truncated_moving "truncated" nii.gz -- "$BIN/reg-ffd" --fixed "$D/image.nii.gz" --moving "$D/truncated.nii.gz" --output-field OUT
bad ffd_zero_spacing "spacing" nii.gz -- "$BIN/reg-ffd" --fixed "$D/zero_spacing.nii.gz" --moving "$D/image.nii.gz" --output-field OUT
bad ffd_field_as_init_nan "NaN" nii.gz -- "$BIN/reg-ffd" --fixed "$D/image.nii.gz" --moving "$D/image.nii.gz" --init "$D/nan_field.nii.gz" --output-field OUT

# Surface correspondence and LDDMM.
bad fiducials_missing_landmark "base_medial" csv -- "$BIN/reg-fiducials" "$D/tet_surface.off" --landmarks "$D/landmarks.csv" -o OUT
bad laplace_landmark_off_surface "from the surface" ply -- "$BIN/reg-laplace" "$D/tet_surface.off" --source-landmarks "$D/landmarks_outside.csv" --target-landmarks "$D/landmarks.csv" -o OUT
bad nicp_truncated_target "truncated.ply" ply -- "$BIN/reg-nicp" --source "$D/tet_surface.off" --target "$D/truncated.ply" -o OUT
bad lddmm_landmark_outside_grid "outside the grid" nii.gz -- "$BIN/reg-lddmm" $Q --reference "$D/image.nii.gz" --source-landmarks "$D/landmarks_outside.csv" --target-landmarks "$D/landmarks_outside.csv" --output-forward OUT
bad lddmm_malformed_landmarks "not-a-number" nii.gz -- "$BIN/reg-lddmm" $Q --reference "$D/image.nii.gz" --source-landmarks "$D/malformed.fcsv" --target-landmarks "$D/landmarks.csv" --output-forward OUT
bad lddmm_no_common_names "in common" nii.gz -- "$BIN/reg-lddmm" $Q --reference "$D/image.nii.gz" --source-landmarks "$D/landmarks.csv" --target-landmarks "$D/other_names.csv" --output-forward OUT
bad lddmm_negative_weight "weight" nii.gz -- "$BIN/reg-lddmm" $Q --reference "$D/image.nii.gz" --source-landmarks "$D/landmarks.csv" --target-landmarks "$D/landmarks_moved.csv" --weights "$D/negative_weight.csv" --output-forward OUT
bad lddmm_duplicate_names "nipple" nii.gz -- "$BIN/reg-lddmm" $Q --reference "$D/image.nii.gz" --source-landmarks "$D/duplicate_names.csv" --target-landmarks "$D/landmarks.csv" --output-forward OUT

# Synthesis, decomposition, pictures.
bad synth_nan_image "NaN" nii.gz -- "$BIN/reg-synth" --image "$D/nan_image.nii.gz" --noise 3 -o OUT
bad synth_zero_direction "non-zero" nii.gz -- "$BIN/reg-synth" --reference "$D/image.nii.gz" --shift-direction 0 0 0 --amplitude 4 --ramp-direction 1 0 0 --start 0 --end 10 --output-field OUT
bad decompose_nan_model "NaN" md -- "$BIN/reg-decompose" --model "$D/nan_field.nii.gz" --residual "$D/field.nii.gz" --labels "$D/labels_true.nii.gz" --label 1 --table OUT
bad decompose_absent_label "labels_true.nii.gz" md -- "$BIN/reg-decompose" --model "$D/field.nii.gz" --residual "$D/field.nii.gz" --labels "$D/labels_true.nii.gz" --label 99 --table OUT
bad sample_field_missing_mesh "no such file" vtu -- "$BIN/reg-sample-field" --transform "$D/field.nii.gz" --mesh "$D/absent.ply" -o OUT
bad snapshot_truncated "truncated" png -- "$BIN/reg-snapshot" "$D/truncated.nii.gz" -o OUT
bad snapshot_point_outside "outside" png -- "$BIN/reg-snapshot" "$D/image.nii.gz" --at 500 0 0 -o OUT

echo "bad_inputs_filters: $cases cases, $failures failed"
[ "$cases" -ge 30 ] || { echo "FAIL: fewer than 30 cases"; exit 1; }
[ "$failures" -eq 0 ]
