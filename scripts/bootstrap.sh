#!/usr/bin/env bash
# Set up everything Virtual fish needs on a fresh Debian machine, as root: the Mesa/EGL packages for
# headless OpenGL, a virtual environment in .venv, and the package with its test and cluster extras.
# Safe to run again: it installs only what is missing or changed.
set -euo pipefail
cd "$(dirname "$0")/.."

apt_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libglib2.0-0 systemd xvfb chromium chromium-driver)
missing=()
for p in "${apt_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
python3 -c "import venv, ensurepip" 2>/dev/null || missing+=(python3-venv)
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
  echo "bootstrap: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

python3 -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "bootstrap: Python >= 3.11 is needed, found " + sys.version.split()[0])'
[ -x .venv/bin/python ] || python3 -m venv .venv
extras=test,cluster  # the tests run a real Dask LocalCluster
stamp=$( (cat pyproject.toml; echo "$extras") | sha256sum | cut -d' ' -f1)
if [ "$(cat .venv/.vfish-installed 2>/dev/null)" != "$stamp" ] || ! .venv/bin/python -c "import rig" 2>/dev/null; then
  echo "bootstrap: installing the vfish package and its $extras extras into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[$extras]"
  echo "$stamp" > .venv/.vfish-installed
fi
