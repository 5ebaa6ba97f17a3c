#!/usr/bin/env bash
# One set-up for newcomers, the tests and CI: system packages, a venv in .venv, CPU torch, the
# project with its test extras. Idempotent: a second run with nothing changed takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd)"
VENV="${CAMP_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"

log() { printf '[setup] %s\n' "$*"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
  log "need root for: $*  (run this script as root or install sudo)"; return 1; fi; }

# --- system packages ----------------------------------------------------------------------------
# SAPIEN renders through Vulkan; on a CPU machine that is Mesa's lavapipe, which must be Mesa >= 24.3
# (Debian 12's own 22.3 lacks VK_KHR_external_semaphore_fd). Debian 12 gets it from bookworm-backports.
mesa_ok() {
  local v
  v="$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)"
  [ -n "$v" ] && dpkg --compare-versions "$v" ge 24.3 && dpkg -s libvulkan1 >/dev/null 2>&1
}
if [ "${CAMP_SKIP_SYSTEM:-0}" != 1 ] && command -v apt-get >/dev/null; then
  if ! mesa_ok; then
    codename="$(. /etc/os-release; echo "${VERSION_CODENAME:-}")"
    target=()
    if [ "$codename" = bookworm ]; then
      if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
        # same mirror as the machine's own Debian suites
        mirror="$(grep -hs '^URIs:' /etc/apt/sources.list.d/debian.sources | head -1 | awk '{print $2}')"
        [ -n "$mirror" ] || mirror="$(grep -hs '^deb ' /etc/apt/sources.list | grep -v security | head -1 | awk '{print $2}')"
        [ -n "$mirror" ] || { log "cannot find the Debian mirror in /etc/apt; add bookworm-backports by hand"; exit 1; }
        log "adding the bookworm-backports suite from $mirror (for Mesa >= 24.3)"
        as_root tee /etc/apt/sources.list.d/camp-backports.sources >/dev/null <<SRC
Types: deb
URIs: $mirror
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
      fi
      target=(-t bookworm-backports)
    fi
    log "installing Vulkan (lavapipe) packages"
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "${target[@]}" \
      mesa-vulkan-drivers libvulkan1 vulkan-tools >/dev/null
  fi
  # libegl/libgl for PyBullet's and SAPIEN's loaders; small and usually present already
  need=()
  for p in libgl1 libegl1 libglib2.0-0; do dpkg -s "$p" >/dev/null 2>&1 || need+=("$p"); done
  if [ "${#need[@]}" -gt 0 ]; then
    log "installing ${need[*]}"
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "${need[@]}" >/dev/null
  fi
fi

# --- python environment -------------------------------------------------------------------------
if [ ! -x "$VENV/bin/python" ]; then
  log "creating venv at $VENV"
  "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"
stamp="$VENV/.camp-setup-stamp"
want="$(cat setup.cfg pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && "$VPY" -c "import camp, torch" 2>/dev/null; then
  log "python environment up to date ($VENV)"
else
  "$VPY" -m pip install -q --upgrade pip setuptools wheel
  # torch first: a plain 'torch' requirement would pull a multi-GB CUDA build. This one is the
  # CPU wheel (any torch >= 2.1 already installed is kept).
  if ! "$VPY" -c "import torch, sys; sys.exit(0 if tuple(map(int, torch.__version__.split('+')[0].split('.')[:2])) >= (2, 1) else 1)" 2>/dev/null; then
    log "installing torch==2.13.0 (CPU)"
    "$VPY" -m pip install -q "torch==2.13.0"
  fi
  log "installing the project with its test extras"
  "$VPY" -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
log "ready: source $VENV/bin/activate"
