#!/usr/bin/env bash
# The demo command of the README: set up, build, and run the main job on the built-in phantom.
# Output goes to ${1:-out/demo}; the last lines printed say where the figures and tables are.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$root/out/demo}"
"$root/scripts/setup.sh"
REGFEM_BUILD_DIR="$root/build" "$root/scripts/build.sh"
export PATH="$root/build/bin:$PATH"
mkdir -p "$out"
# The main job: the prone->supine MRI-to-MRI experiment (seed 000, issue 7), about 2 minutes on
# 2 idle cores. REGFEM_DEMO=foundation runs the shorter known-warp recovery instead.
if [[ "${REGFEM_DEMO:-mri2mri}" == mri2mri ]]; then
  "$root/pipelines/mri2mri.sh" --preset demo "$out/mri2mri"
  echo "demo: prone->supine MRI-to-MRI experiment on two phantom volunteers: $out/mri2mri/summary.md"
else
  "$root/pipelines/demo-foundation.sh" "$out/foundation"
  echo "demo: known-warp recovery on the phantom: $out/foundation"
fi
