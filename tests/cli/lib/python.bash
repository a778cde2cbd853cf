# Sourced by the CLI tests: PY is a Python with numpy and nibabel (Debian's, which
# scripts/setup.sh provides; pyenv's python3 on PATH may lack them). Override with
# REGFEM_PYTHON. A missing package is a failure, not a skip: setup installs them.
PY=""
for p in "${REGFEM_PYTHON:-}" /usr/bin/python3 python3; do
  if [ -n "$p" ] && command -v "$p" >/dev/null && "$p" -c 'import nibabel, numpy' 2>/dev/null; then PY=$p; break; fi
done
[ -n "$PY" ] || { echo "FAIL: needs python3 with nibabel and numpy (scripts/setup.sh installs them)"; exit 1; }
