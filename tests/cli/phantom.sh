#!/usr/bin/env bash
# reg-phantom and reg-snapshot from the command line: a small run, and bad inputs that must give
# one clear line, a non-zero exit and no output.  Called as: phantom.sh BIN_DIR SCRATCH_DIR SOURCE_DIR
set -u
BIN=$1; S=$2
rm -rf "$S"; mkdir -p "$S"
fail=0
check_error() {  # check_error EXPECTED_RC OUTPUT_THAT_MUST_NOT_EXIST -- command...
  local want=$1 out=$2; shift 3
  "$@" >"$S/stdout" 2>"$S/stderr"; local rc=$?
  local lines; lines=$(wc -l <"$S/stderr")
  if [ "$rc" -ne "$want" ] || [ "$lines" -ne 1 ] || [ -e "$out" ]; then
    echo "FAIL (rc $rc, $lines stderr lines, output exists: $([ -e "$out" ] && echo yes || echo no)): $*"; cat "$S/stderr"; fail=1
  else
    echo "ok: $(cat "$S/stderr")"
  fi
}

# A coarse phantom with the known warp.
"$BIN/reg-phantom" -o "$S/ph" --voxel-size 3 3 3 --mesh-spacing 4 --known-warp --warp-amplitude 10 --quiet \
  --report "$S/ph.json" || { echo "FAIL: reg-phantom"; fail=1; }
for f in prone.nii.gz prone_labels.nii.gz skin.ply chest_wall.ply landmarks.csv phantom.json warped.nii.gz \
         warped_labels.nii.gz warped_skin.ply warped_landmarks.csv u_true.nii.gz u_true_inverse.nii.gz; do
  [ -s "$S/ph/$f" ] || { echo "FAIL: missing $f"; fail=1; }
done
grep -q '"min_det_jacobian"' "$S/ph.json" || { echo "FAIL: report lacks min_det_jacobian"; fail=1; }
[ "$(head -1 "$S/ph/landmarks.csv")" = "name,x,y,z" ] || { echo "FAIL: landmarks header"; fail=1; }
[ "$(grep -c . "$S/ph/landmarks.csv")" -eq 12 ] || { echo "FAIL: landmark count"; fail=1; }
ls -a "$S/ph" | grep -q '^\.reg-phantom' && { echo "FAIL: staging folder left behind"; fail=1; }
grep -q '"render": "resample"' "$S/ph/phantom.json" || { echo "FAIL: the default render is not resample"; fail=1; }
# The analytic render: the same ground truth, another image (own noise, no interpolation).
"$BIN/reg-phantom" -o "$S/pha" --voxel-size 3 3 3 --mesh-spacing 4 --known-warp --warp-amplitude 10 --quiet \
  --render analytic || { echo "FAIL: reg-phantom --render analytic"; fail=1; }
grep -q '"render": "analytic"' "$S/pha/phantom.json" || { echo "FAIL: phantom.json lacks the analytic render"; fail=1; }
cmp -s "$S/ph/u_true.nii.gz" "$S/pha/u_true.nii.gz" || { echo "FAIL: u_true depends on the render"; fail=1; }
cmp -s "$S/ph/warped.nii.gz" "$S/pha/warped.nii.gz" && { echo "FAIL: analytic render equals the resampled image"; fail=1; }
# --warp-border-motion: one more smooth step that reaches the field of view's borders (session 13).
"$BIN/reg-phantom" -o "$S/phb" --voxel-size 3 3 3 --mesh-spacing 4 --known-warp --warp-amplitude 10 --quiet \
  --warp-border-motion 2 || { echo "FAIL: reg-phantom --warp-border-motion"; fail=1; }
grep -q '"border_motion_mm": 2' "$S/phb/phantom.json" || { echo "FAIL: phantom.json lacks the border motion"; fail=1; }
cmp -s "$S/ph/u_true.nii.gz" "$S/phb/u_true.nii.gz" && { echo "FAIL: the border motion left u_true as it was"; fail=1; }

# Pictures.
"$BIN/reg-snapshot" "$S/ph/warped.nii.gz" -o "$S/all.png" --plane all --overlay-labels "$S/ph/warped_labels.nii.gz" \
  --field "$S/ph/u_true.nii.gz" --landmarks "$S/ph/warped_landmarks.csv" --at 80 10 0 --quiet --report "$S/snap.json" \
  || { echo "FAIL: reg-snapshot"; fail=1; }
[ "$(head -c 8 "$S/all.png" | od -An -tx1 | tr -d ' \n')" = "89504e470d0a1a0a" ] || { echo "FAIL: not a PNG"; fail=1; }
grep -q '"arrows": [1-9]' "$S/snap.json" || { echo "FAIL: no arrows drawn"; cat "$S/snap.json"; fail=1; }
"$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/jac.png" --field "$S/ph/u_true_inverse.nii.gz" --jacobian --quiet \
  || { echo "FAIL: reg-snapshot --jacobian"; fail=1; }
"$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/cb.png" --checkerboard "$S/ph/warped.nii.gz" --plane sagittal --quiet \
  || { echo "FAIL: reg-snapshot --checkerboard"; fail=1; }
"$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/diff.png" --difference "$S/ph/warped.nii.gz" --plane coronal --quiet \
  || { echo "FAIL: reg-snapshot --difference"; fail=1; }

# Bad inputs.
check_error 1 "$S/bad1" -- "$BIN/reg-phantom" -o "$S/bad1" --tumour-diameter 0
check_error 1 "$S/bad2" -- "$BIN/reg-phantom" -o "$S/bad2" --voxel-size 0 1 1
check_error 1 "$S/bad3" -- "$BIN/reg-phantom" -o "$S/bad3" --tumour-centre -20 0 0
check_error 1 "$S/bad4" -- "$BIN/reg-phantom" -o "$S/bad4" --fibroglandular-fraction 1.5
check_error 1 "$S/bad5" -- "$BIN/reg-phantom" -o "$S/bad5" --known-warp --warp-amplitude 80
check_error 2 "$S/bad6" -- "$BIN/reg-phantom" -o "$S/bad6" --no-such-option
check_error 2 "$S/bad7" -- "$BIN/reg-phantom" -o "$S/bad7" --known-warp --render bicubic
check_error 1 "$S/bad8" -- "$BIN/reg-phantom" -o "$S/bad8" --known-warp --warp-border-motion 1000
check_error 1 "$S/x.png" -- "$BIN/reg-snapshot" "$S/missing.nii.gz" -o "$S/x.png"
check_error 1 "$S/x.png" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/x.png" --plane oblique
check_error 1 "$S/x.png" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/x.png" --at 0 0 900
check_error 1 "$S/x.png" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/x.png" --jacobian
check_error 1 "$S/x.jpg" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/x.jpg"
check_error 1 "$S/nodir/x.png" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/nodir/x.png"
check_error 1 "$S/x.png" -- "$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/x.png" --overlay-labels "$S/ph/skin.ply"
# An existing picture is not damaged by a failed run.
cp "$S/all.png" "$S/keep.png"; sum_before=$(md5sum <"$S/keep.png")
"$BIN/reg-snapshot" "$S/ph/prone.nii.gz" -o "$S/keep.png" --plane oblique 2>/dev/null
[ "$(md5sum <"$S/keep.png")" = "$sum_before" ] || { echo "FAIL: existing picture damaged"; fail=1; }
exit $fail
