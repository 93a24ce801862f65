#!/usr/bin/env bash
# Installs the Debian 12 packages the build and the tests need. Idempotent: installs only what is missing,
# and runs apt-get update only when something is.
set -euo pipefail
packages=(
  build-essential cmake pkg-config
  libeigen3-dev coinor-libipopt-dev libslicot-dev
  libusb-1.0-0-dev libspdlog-dev libyaml-cpp-dev catch2 libsystemd-dev nlohmann-json3-dev libcli11-dev
  prometheus-cpp-dev curl
  libplplot-dev plplot-driver-cairo fonts-dejavu-core
  rt-tests stress-ng systemd iproute2 jq
  python3 python3-dev pybind11-dev python3-numpy python3-torch
  munge slurm-wlm
  clang-14 libclang-rt-14-dev  # the fuzz harnesses (libFuzzer): built in make test, run by scripts/fuzz.sh
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
