#!/usr/bin/env bash
# Recreate the peer-benchmark venv (Python/NumPy/OpenCV reference implementations in
# shared/peers/peer_pipeline.py) with the exact versions of shared/peers/results.md.
# Idempotent: if the venv already holds exactly these pins it does nothing; otherwise it
# (re)installs them. Needs python3 = CPython 3.11 and PyPI only.
#
#   bash scripts/peers-venv.sh            # venv at /tmp/rilievo-peers/venv
#   VENV=/some/dir bash scripts/peers-venv.sh
#   FORCE=1 bash scripts/peers-venv.sh    # wipe and rebuild
set -euo pipefail
VENV=${VENV:-/tmp/rilievo-peers/venv}
PYTHON=${PYTHON:-python3}

# Pins: the "Machine and software" table of shared/peers/results.md (all on PyPI as of
# the day this was written; none needed a substitute).
PINS=(
  numpy==2.4.6
  scipy==1.17.1
  scikit-image==0.26.0
  opencv-python-headless==5.1.0.95
  numexpr==2.14.2
  numpy-stl==4.1.4
  imageio==2.38.2
  lazy-loader==0.6
  networkx==3.6.1
  packaging==26.4
  pillow==13.0.0
  python-utils==5.0.0
  tifffile==2026.3.3
  typing_extensions==4.16.0
)

pyver=$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
[ "$pyver" = "3.11" ] || { echo "need CPython 3.11, $PYTHON is $pyver" >&2; exit 1; }

want=$(printf '%s\n' "${PINS[@]}" | tr 'A-Z_' 'a-z-' | sort)
have() {  # installed name==version, normalised the same way
  "$VENV/bin/python" -m pip list --format=freeze --disable-pip-version-check 2>/dev/null \
    | tr 'A-Z_' 'a-z-' | grep -v -E '^(pip|setuptools|wheel)==' | sort
}

if [ "${FORCE:-0}" = 1 ]; then rm -rf "$VENV"; fi
if [ -x "$VENV/bin/python" ] && [ "$(have)" = "$want" ]; then
  echo "peer venv $VENV already up to date"
else
  [ -x "$VENV/bin/python" ] || { mkdir -p "$(dirname "$VENV")"; "$PYTHON" -m venv "$VENV"; }
  # --no-deps + full pin list = exactly this set, nothing resolved to a newer version.
  "$VENV/bin/python" -m pip install --disable-pip-version-check --no-deps --only-binary=:all: "${PINS[@]}"
  extra=$(comm -13 <(echo "$want") <(have) || true)
  if [ -n "$extra" ]; then
    echo "removing packages not in the pin list: $extra" >&2
    "$VENV/bin/python" -m pip uninstall -y --disable-pip-version-check $(echo "$extra" | sed 's/==.*//')
  fi
  [ "$(have)" = "$want" ] || { echo "venv does not match the pins:"; diff <(echo "$want") <(have); exit 1; } >&2
  "$VENV/bin/python" -m pip check --disable-pip-version-check
fi
"$VENV/bin/python" - <<'PY'
import cv2, numexpr, numpy, scipy, skimage, stl, json
print(json.dumps({"numpy": numpy.__version__, "scipy": scipy.__version__,
                  "skimage": skimage.__version__, "cv2": cv2.__version__,
                  "numexpr": numexpr.__version__, "cv2_threads": cv2.getNumThreads(),
                  "numexpr_threads": numexpr.get_num_threads()}))
PY
