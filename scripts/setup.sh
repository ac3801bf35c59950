#!/usr/bin/env bash
# Set up everything dualres needs on a fresh Debian machine; idempotent.
#  - Debian packages for headless MuJoCo rendering (EGL via Mesa; OSMesa as a fallback)
#  - a virtual environment in .venv with dualres and its dev tools installed (editable)
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
DEB_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6)

missing=()
for pkg in "${DEB_PACKAGES[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null && SUDO=sudo
  $SUDO apt-get update -qq || true
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null \
    || echo "setup: warning: apt-get could not install ${missing[*]}; MuJoCo rendering needs EGL (or OSMesa)" >&2
fi

if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.dualres-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing dualres and its dependencies into .venv (first time: ~2 min)"
  .venv/bin/pip install -q --upgrade pip
  # torch is pinned (==2.13.0): pip takes the CPU wheel kept on this machine's disk.
  .venv/bin/pip install -q -e '.[dev,ray]'
  touch "$stamp"
fi
echo "setup: ready (.venv)"
