#!/usr/bin/env bash
# Installs the Debian packages metrofarm needs (when missing), then
# configures and builds into the given folder.
#   scripts/setup.sh BUILD_DIR [extra cmake arguments...]
#   scripts/setup.sh --packages-only [more packages...]   (installs, no build)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
packages_only=0
more=()
if [ "${1:-}" = "--packages-only" ]; then
  packages_only=1
  shift
  more=("$@")
  set --
fi
build="${1:-$here/build}"
shift || true

packages=(
  build-essential cmake pkg-config clang-format git
  libembree-dev libopenexr-dev libuv1-dev libprotobuf-c-dev protobuf-c-compiler
  libjansson-dev libassimp-dev libpng-dev libstb-dev libcmocka-dev libssl-dev libsqlite3-dev libzstd-dev iproute2
  libmicrohttpd-dev chromium openssl curl
  python3 python3-yaml
  ${more[@]+"${more[@]}"}
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "setup: run as root to install packages" >&2; exit 1; }
    sudo=sudo
  fi
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

[ "$packages_only" -eq 1 ] && exit 0

cmake -S "$here" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
cmake --build "$build" -j"$(nproc)"
