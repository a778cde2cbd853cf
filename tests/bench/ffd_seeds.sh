#!/usr/bin/env bash
# FFD robustness over phantom seeds: reg-ffd on the analytic mono- and multi-modal phantom pairs of
# several seeds (independent texture, noise and bias), one run each; RMSE of the recovered field
# inside the breast, the multi / mono ratio per seed (issue 4: ≤ 1.5x), CPU (user + sys of reg-ffd),
# and the medians / worst case over the seeds. Pairs are cached in OUT/pairs.
#
#   tests/bench/ffd_seeds.sh [BUILD_DIR] [OUT_DIR] [-- extra reg-ffd options]
#   env: SEEDS ("1 2 3 4 5"), VOXEL (2.0, in-plane mm; slices 2.5 mm), NOISE (10), THREADS (2), TAG (run),
#        OFFSET (0: both images on one grid; F: the moving image on the grid shifted by F voxels along
#        every axis, as two scans are — same-grid pairs reward the grid coincidence, docs/register.md),
#        PV_STEP (partial-volume sub-sample spacing of the renders, mm; empty: the phantom default),
#        GLOBAL_BUMP (mm: `bench-ffd prepare --global-bump`, a smooth motion that reaches the field of
#        view's borders on top of the known warp; empty: none)
#
# One run per seed: read the spread over seeds, not a single row. Prints a markdown table.
set -euo pipefail
src="$(cd "$(dirname "$0")/../.." && pwd)"
build="${1:-$src/build}"; out="${2:-$src/build/bench-ffd-seeds}"
shift $(( $# >= 2 ? 2 : $# )); [ "${1:-}" = "--" ] && shift
bin="$build/bin"; seeds="${SEEDS:-1 2 3 4 5}"; voxel="${VOXEL:-2.0}"; noise="${NOISE:-10}"
threads="${THREADS:-2}"; tag="${TAG:-run}"; offset="${OFFSET:-0}"
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
mkdir -p "$out/pairs" "$out/$tag"

echo "reg-ffd options: ${*:-(defaults)}; voxel ${voxel} x ${voxel} x 2.5 mm, noise ${noise}, moving grid offset ${offset} voxel"
echo "| seed | mono mm | multi mm | multi / mono | min det J mono / multi | CPU mono / multi s |"
echo "| --- | --- | --- | --- | --- | --- |"
rows="$out/$tag/rows.txt"; : > "$rows"
for seed in $seeds; do
  declare -A rmse=() jmin=() cpu=()
  for pair in mono multi; do
    d="$out/pairs/v${voxel}_n${noise}_s${seed}_${pair}$([ "$offset" = 0 ] || echo "_off${offset}")${PV_STEP:+_pv$PV_STEP}${GLOBAL_BUMP:+_gb$GLOBAL_BUMP}"
    if [ ! -f "$d/u_true.nii.gz" ]; then
      mkdir -p "$d"
      "$bin/bench-ffd" prepare "$d" --voxel "$voxel" --seed "$seed" --noise "$noise" \
        $([ $pair = multi ] && echo --multimodal) $([ "$offset" = 0 ] || echo --moving-offset "$offset") ${PV_STEP:+--pv-step "$PV_STEP"} ${GLOBAL_BUMP:+--global-bump "$GLOBAL_BUMP"} > /dev/null
    fi
    u="$out/$tag/u_s${seed}_${pair}.nii.gz"
    t="$out/$tag/time_s${seed}_${pair}.txt"
    /usr/bin/time -f "%U %S" -o "$t" "$bin/reg-ffd" --quiet --threads "$threads" --fixed "$d/fixed.nii.gz" \
      --moving "$d/moving.nii.gz" --output-field "$u" --report "$out/$tag/report_s${seed}_${pair}.json" "$@"
    read -r r _ _ j _ <<< "$("$bin/bench-ffd" evaluate "$d" "$u")"
    rmse[$pair]=$r; jmin[$pair]=$j; cpu[$pair]=$(awk '{printf "%.1f", $1 + $2}' "$t")
  done
  ratio=$(awk -v a="${rmse[multi]}" -v b="${rmse[mono]}" 'BEGIN {printf "%.2f", a / b}')
  echo "${rmse[mono]} ${rmse[multi]} $ratio" >> "$rows"
  printf "| %s | %.3f | %.3f | %s | %.3f / %.3f | %s / %s |\n" "$seed" "${rmse[mono]}" "${rmse[multi]}" "$ratio" \
    "${jmin[mono]}" "${jmin[multi]}" "${cpu[mono]}" "${cpu[multi]}"
done
median() { sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
printf "| median | %.3f | %.3f | %.2f | | |\n" "$(cut -d' ' -f1 "$rows" | median)" "$(cut -d' ' -f2 "$rows" | median)" \
  "$(cut -d' ' -f3 "$rows" | median)"
printf "| worst | %.3f | %.3f | %.2f | | |\n" "$(cut -d' ' -f1 "$rows" | sort -g | tail -1)" \
  "$(cut -d' ' -f2 "$rows" | sort -g | tail -1)" "$(cut -d' ' -f3 "$rows" | sort -g | tail -1)"
