#!/usr/bin/env bash
# Create the project's virtual environment (pip route) from a Python >= 3.12 on this machine.
# Usage: tools/make-venv.sh [VENV_DIR]   (default .venv)
set -euo pipefail
venv=${1:-.venv}
ok() { "$1" -c 'import sys, venv; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; }
py=""
candidates=(python3.13 python3.12)
root=${PYENV_ROOT:-$HOME/.pyenv}
for v in $(ls -d "$root"/versions/3.1[2-9]* 2>/dev/null | sort -rV); do
  candidates+=("$v/bin/python3")
done
candidates+=(python3)
for c in "${candidates[@]}"; do
  if ok "$c"; then py=$c; break; fi
done
if [ -z "$py" ]; then
  echo "make-venv: no Python >= 3.12 found (tried ${candidates[*]}); install one, or use" \
       "the conda route (environment.yml)" >&2
  exit 1
fi
echo "make-venv: using $("$py" -c 'import sys; print(sys.executable, sys.version.split()[0])')"
"$py" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
# The 'wheels' extra brings DOLFINx 0.11 with complex PETSc/SLEPc/MUMPS and MPICH.
"$venv/bin/python" -m pip install --quiet -e ".[wheels,test]"
"$venv/bin/python" -c "import pncdolfinx._stack, dolfinx, petsc4py.PETSc as P; \
assert P.ScalarType().dtype.kind == 'c', 'PETSc must have complex scalars'; \
print('make-venv: DOLFINx', dolfinx.__version__, 'with', P.ScalarType.__name__)"
