#!/usr/bin/env bash
# Installs everything meshcvd needs to build, test, fuzz and benchmark, from Debian 12 packages.
# Usage: scripts/install-deps.sh            (as root, or with sudo available)
set -euo pipefail
pkgs=(build-essential cmake ninja-build pkg-config
      libcli11-dev libfast-float-dev zlib1g-dev libdeflate-dev libtbb-dev libembree-dev libeigen3-dev
      libgtest-dev libbenchmark-dev
      clang-14 libclang-rt-14-dev)   # clang: sanitizer build and libFuzzer targets of the test suite
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then exit 0; fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
