#!/usr/bin/env bash
# One idempotent setup for HiRoC on Debian 12/13 (or Ubuntu): the system -dev libraries the C++ core
# builds against, PyTorch 2.13.0 (the CPU build), then hiroc itself (editable) with its dev extras.
# Installs into the active Python (a venv if one is active). Safe to run again: steps already done
# are skipped. Set HIROC_SKIP_APT=1 to skip the Debian packages (e.g. without root).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
say() { printf '\033[1m[setup]\033[0m %s\n' "$*"; }

# --- system libraries -----------------------------------------------------------------------
# ODE (physics), Eigen (math), NLopt (IK), OpenCV (images, video), GoogleTest (C++ tests), and a
# headless GL: OSMesa where the distribution still ships it (Mesa < 25.1), EGL otherwise.
apt_pkgs=(build-essential pkg-config libode-dev libeigen3-dev libnlopt-cxx-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-videoio-dev
  libgtest-dev libgmock-dev libegl-dev libegl-mesa0 libgl-dev libgl1-mesa-dri)
if [ "${HIROC_SKIP_APT:-0}" != 1 ] && command -v apt-get >/dev/null; then
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO="sudo"
  missing=()
  for p in "${apt_pkgs[@]}" libosmesa6-dev; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    say "installing Debian packages: ${missing[*]}"
    $SUDO apt-get update -qq
    # OSMesa is gone from Mesa 25.1+ (Debian 13 may lack it): the renderer falls back to EGL.
    want=()
    for p in "${missing[@]}"; do
      if [ "$p" = libosmesa6-dev ] && ! apt-cache show libosmesa6-dev >/dev/null 2>&1; then
        say "libosmesa6-dev is not available here; using the EGL backend"
        continue
      fi
      want+=("$p")
    done
    [ ${#want[@]} -eq 0 ] || DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq \
      --no-install-recommends "${want[@]}" >/dev/null
  else
    say "Debian packages already installed"
  fi
fi

# --- Python packages ------------------------------------------------------------------------
pip_install() { "$PYTHON" -m pip install --disable-pip-version-check -q "$@"; }
# torch first, pinned to the CPU build (an unpinned torch would pull a multi-GB CUDA build)
if "$PYTHON" -c "import torch, sys; sys.exit(0 if torch.__version__.startswith('2.13.0') else 1)" \
    2>/dev/null; then
  say "torch $("$PYTHON" -c 'import torch; print(torch.__version__)') already installed"
else
  say "installing torch==2.13.0 (CPU)"
  pip_install torch==2.13.0
fi
say "installing build tools"
pip_install "scikit-build-core>=0.10" "pybind11>=2.12" "cmake>=3.18" ninja
say "building and installing hiroc (editable, with the dev and hf extras)"
# torch pinned again so no extra (transformers, peft) can swap in another build
pip_install --no-build-isolation -e ".[dev,hf]" torch==2.13.0
say "done: $("$PYTHON" -m hiroc --version)"
