#!/usr/bin/env bash
# `make package`'s recipe (docs/bench.md §10): a tree configured for /usr and /etc and for one bench, built,
# then CPack. The bench is two build settings: the configuration the unit starts (BENCH_CONFIG, a name in
# configs/) and the Aero 2's USB id (USB_ID=vvvv:pppp as lsusb prints it), which goes into the udev rule and
# into the packaged configs/aero2.yaml (aero2.usb.vid/pid). USB_ID=none builds a package without either (the
# udev rule then matches no device). Prints the path of the .deb on its last line.
#   usage: scripts/package.sh DEB_DIR BENCH_CONFIG USB_ID JOBS
set -euo pipefail
dir=$1
config=$2
usb=$3
jobs=${4:-2}
if [ ! -f "configs/$config.yaml" ]; then
  echo "make package: BENCH_CONFIG=$config: there is no configs/$config.yaml (the unit's configuration)" >&2
  exit 2
fi
hex='[0-9a-fA-F][0-9a-fA-F][0-9a-fA-F][0-9a-fA-F]'
# shellcheck disable=SC2254
case "$usb" in
  none) ids=() ;;
  $hex:$hex)
    usb=$(printf '%s' "$usb" | tr 'A-F' 'a-f')  # sysfs and udev spell them in lower case
    ids=(-DAERO2_USB_VENDOR_ID="${usb%%:*}" -DAERO2_USB_PRODUCT_ID="${usb##*:}") ;;
  *)
    echo "make package: USB_ID='$usb': give the Aero 2's USB id as lsusb prints it, USB_ID=vvvv:pppp" \
         "(docs/bench.md §3), or USB_ID=none for a package without one" >&2
    exit 2 ;;
esac
launcher=()
if command -v ccache >/dev/null; then launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache); fi
cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release -DAERO2_WERROR=ON -DAERO2_BUILD_TESTS=OFF \
  -DCMAKE_INSTALL_PREFIX=/usr -DCMAKE_INSTALL_SYSCONFDIR=/etc -DAERO2_CONFIG_FILE="/etc/aero2/$config.yaml" \
  -DAERO2_USB_VENDOR_ID=VVVV -DAERO2_USB_PRODUCT_ID=PPPP "${ids[@]}" "${launcher[@]}" >/dev/null
cmake --build "$dir" -j"$jobs"
rm -f "$dir"/aero2_*.deb
(cd "$dir" && cpack -G DEB >/dev/null)
ls -1 "$(cd "$dir" && pwd)"/aero2_*.deb
