# pipelines/lib/common.bash — the prologue the pipeline scripts share. Source it first thing:
#   source "$(dirname "${BASH_SOURCE[0]}")/lib/common.bash" NAME
# It sets strict mode (set -euo pipefail) and
#   here   the pipelines/ folder (absolute)
#   BIN    the regfem tools: $REGFEM_BIN, default build/bin beside pipelines/
#   PY     python3 with numpy/nibabel/h5py: $REGFEM_PYTHON, default Debian's /usr/bin/python3
#   T TOOL ARGS...   runs TOOL from BIN if it is there, else from PATH
#   die MSG          prints "NAME: MSG" on stderr and exits 1
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${REGFEM_BIN:-$here/../build/bin}"
PY="${REGFEM_PYTHON:-/usr/bin/python3}"
regfem_script_name="${1:?common.bash: pass the script name}"
T() { local t="$1"; shift; if [[ -x "$BIN/$t" ]]; then "$BIN/$t" "$@"; else "$t" "$@"; fi; }
die() { echo "$regfem_script_name: $*" >&2; exit 1; }
