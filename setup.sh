#!/usr/bin/env bash
# Set up automa on a fresh Debian/Ubuntu machine: system packages, then .venv.
set -euo pipefail
cd "$(dirname "$0")"

APT_PACKAGES=(
  graphviz               # `dot`, for automa viz
  libegl1 libgl1 libgles2 libosmesa6 libglu1-mesa   # offscreen MuJoCo rendering
)
if command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
  missing=()
  for pkg in "${APT_PACKAGES[@]}"; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
else
  echo "setup.sh: no apt-get; install these yourself: ${APT_PACKAGES[*]}" >&2
fi

PYTHON="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# torch first, from the pinned CPU build; an unpinned torch would pull a CUDA build.
.venv/bin/python -m pip install -q -c constraints.txt torch==2.13.0
.venv/bin/python -m pip install -q -c constraints.txt -e '.[robot,language,viz,lsp,dev]'
echo "setup.sh: ready; run .venv/bin/automa --help"
