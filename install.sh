#!/usr/bin/env bash
# Installs footfe and everything it needs on a fresh Debian machine (run as root), into .venv/.
#   Debian: SuiteSparse + OpenBLAS (fast CHOLMOD), CalculiX (independent cross-check solver),
#   CGAL + Eigen (pygalmesh, the tet mesher, builds from source: ~6 min the first time).
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive
if command -v apt-get >/dev/null; then
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends libsuitesparse-dev libopenblas0-pthread calculix-ccx libcgal-dev libeigen3-dev chromium >/dev/null
fi
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[cholmod,pardiso,test]"
echo "footfe installed in $(pwd)/.venv"
