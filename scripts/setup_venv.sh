#!/usr/bin/env bash
# Create .venv (if missing) with a Python 3.12/3.13 and install runecal with everything it needs.
# Idempotent; called by the Makefile. Usage: scripts/setup_venv.sh [VENV_DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
venv=${1:-$here/.venv}
if [ ! -x "$venv/bin/python" ]; then
  py=$("$here/scripts/find_python.sh")
  echo "runecal set-up: creating $venv with $py ($("$py" --version 2>&1))"
  "$py" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check -q)
"${pip[@]}" install --upgrade pip >/dev/null
"${pip[@]}" install -e "$here[test]"
# mrcal: no deps (pyfltk is GUI only and does not build; opencv-python-headless would shadow the
# contrib build), then its runtime needs.
"${pip[@]}" install --no-deps "mrcal>=2.4"
"${pip[@]}" install numpysane gnuplotlib shapely pyyaml
# Only opencv-contrib-python-headless may provide cv2.
for other in opencv-python-headless opencv-python opencv-contrib-python; do
  if "$venv/bin/python" -m pip show "$other" >/dev/null 2>&1; then
    echo "runecal set-up: removing $other (it would shadow opencv-contrib-python-headless)"
    "${pip[@]}" uninstall -y "$other"
    "${pip[@]}" install --force-reinstall --no-deps opencv-contrib-python-headless
  fi
done
"$venv/bin/python" -c "import cv2, mrcal, numpy; print('runecal set-up: ok (python', __import__('sys').version.split()[0], ', opencv', cv2.__version__, ', mrcal', mrcal.__version__ if hasattr(mrcal, '__version__') else '?', ', numpy', numpy.__version__, ')')"
# pip install -e builds the kernels of runecal/_native/ in place (setup.py); report what loads.
"$venv/bin/python" -c "from runecal._native.loader import LIBRARIES; bad = [lib.module for lib in LIBRARIES if not lib.built()]; print('runecal set-up: compiled kernels ' + ('built' if not bad else 'not built (' + ', '.join(bad) + '; no C compiler?): the numpy versions run, slower'))"
touch "$venv/.installed"
