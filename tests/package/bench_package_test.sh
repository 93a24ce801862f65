#!/usr/bin/env bash
# docs/bench.md §0, steps 1, 3 and 6, as written, on a machine without systemd or an Aero 2:
#   make package BENCH_CONFIG=aero2 USB_ID=ABCD:12ef   (its recipe, scripts/package.sh)
#   the package installed into a temporary root (dpkg --root: its post-install script makes the aero2 user
#   there); `dpkg -L aero2` lists the udev rule, which matches the ids given to the build
#   the unit's ExecStart run by hand as the unit's User= (setpriv, the uid from the root's /etc/passwd), its
#   paths under the temporary root, RuntimeDirectory/StateDirectory made as systemd would, against the
#   emulated libhil (LD_LIBRARY_PATH): the aero2 backend from the installed configuration; with no Aero 2 on
#   USB it stops with exit 4 naming the id. The same ExecStart on a copy of that file with only
#   `usb.check: false` (this machine has no USB device to find) runs disarmed: status over the socket.
#   usage: bench_package_test.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1
build=$2
work=$(mktemp -d /tmp/aero2-package-XXXXXX)
chmod 755 "$work"
daemon_pid=""
cleanup() {
  if [ -n "$daemon_pid" ]; then kill -KILL "$daemon_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

cd "$src"
# Its own tree beside the build folder (same depth: ccache finds the build's objects under CCACHE_BASEDIR).
echo "== make package BENCH_CONFIG=aero2 USB_ID=ABCD:12ef (scripts/package.sh into $build-package)"
deb=$(bash scripts/package.sh "$build-package" aero2 ABCD:12ef 2 | tail -n 1)
[ -f "$deb" ] || fail "no package: $deb"
echo "package: $deb"

root=$work/root
mkdir -p "$root/var/lib/dpkg/info" "$root/var/lib/dpkg/updates" "$root/etc"
touch "$root/var/lib/dpkg/status"
touch "$root/etc/passwd" "$root/etc/group"
echo "== dpkg --root $root -i (post-install script chrootless: DPKG_ROOT)"
dpkg --root="$root" --force-depends --force-script-chrootless --log=/dev/null -i "$deb" >"$work/dpkg.log" 2>&1 ||
  { cat "$work/dpkg.log"; fail "dpkg -i"; }
rules=$(dpkg --root="$root" -L aero2 | grep '/99-aero2.rules$') || fail "dpkg -L aero2 lists no udev rule"
echo "dpkg -L aero2: $rules"
grep -q 'ATTR{idVendor}=="abcd", ATTR{idProduct}=="12ef"' "$root$rules" || fail "the udev rule lacks abcd:12ef: $(grep idVendor "$root$rules")"
grep -q 'vid: "abcd"' "$root/etc/aero2/aero2.yaml" && grep -q 'pid: "12ef"' "$root/etc/aero2/aero2.yaml" ||
  fail "the packaged aero2.yaml lacks the id"

unit=$root/usr/lib/systemd/system/aero2d.service
exec_start=$(sed -n 's/^ExecStart=//p' "$unit")
user=$(sed -n 's/^User=//p' "$unit")
group=$(sed -n 's/^Group=//p' "$unit")
echo "unit: ExecStart=$exec_start, User=$user"
case "$exec_start" in */usr/bin/aero2d\ --config\ /etc/aero2/aero2.yaml\ *) ;; *) fail "ExecStart is not the bench's: $exec_start" ;; esac
uid=$(awk -F: -v u="$user" '$1 == u { print $3 }' "$root/etc/passwd")
gid=$(awk -F: -v g="$group" '$1 == g { print $3 }' "$root/etc/group")
[ -n "$uid" ] && [ -n "$gid" ] || fail "the post-install script made no user $user in $root/etc/passwd"
[ "$uid" != 0 ] || fail "the service user is root"
echo "service user $user: uid $uid, gid $gid (from the package's sysusers.d, in $root/etc/passwd)"

# What systemd does before ExecStart: RuntimeDirectory=aero2, StateDirectory=aero2 owned by the user.
mkdir -p "$work/run/aero2" "$work/state" "$work/lib"
chown "$uid:$gid" "$work/run/aero2" "$work/state"
ln -s "$build/lib/libhil_emulated.so" "$work/lib/libhil.so"  # the SDK's libhil, found by the loader
# The unit's paths are the target system's: here under the temporary root.
cmd=${exec_start//\/usr\/bin\//$root/usr/bin/}
cmd=${cmd//\/etc\/aero2\//$root/etc/aero2/}
cmd=${cmd//\/run\/aero2\//$work/run/aero2/}
as_user() {
  env -i PATH=/usr/bin:/bin LD_LIBRARY_PATH="$work/lib" STATE_DIRECTORY="$work/state" \
    setpriv --reuid="$uid" --regid="$gid" --clear-groups "$@"
}
# The same, replacing the calling (sub)shell: its pid is then the daemon's.
as_user_exec() {
  exec env -i PATH=/usr/bin:/bin LD_LIBRARY_PATH="$work/lib" STATE_DIRECTORY="$work/state" \
    setpriv --reuid="$uid" --regid="$gid" --clear-groups "$@"
}

echo "== ExecStart as $user, the installed configuration: $cmd"
set +e
# shellcheck disable=SC2086
as_user $cmd >"$work/out1" 2>"$work/err1"
code=$?
set -e
cat "$work/err1"
[ "$code" = 4 ] || fail "exit $code, expected 4 (no Aero 2 on USB)"
grep -q "backend unavailable: aero2:" "$work/err1" || fail "not the aero2 backend"
grep -qi "abcd:12ef" "$work/err1" || fail "the USB id given to the build is not in the message"

echo "== the same ExecStart, a copy of the installed file with usb.check: false"
sed 's/^    check: true /    check: false/' "$root/etc/aero2/aero2.yaml" >"$root/etc/aero2/aero2-nousb.yaml"
grep -q '^    check: false' "$root/etc/aero2/aero2-nousb.yaml" || fail "usb.check not found in aero2.yaml"
cmd2=${cmd//aero2\/aero2.yaml/aero2/aero2-nousb.yaml}
# shellcheck disable=SC2086
(as_user_exec $cmd2 >"$work/out2" 2>"$work/err2") &
daemon_pid=$!
socket=$work/run/aero2/aero2d.sock
for _ in $(seq 1 300); do
  [ -S "$socket" ] && break
  kill -0 "$daemon_pid" 2>/dev/null || { cat "$work/err2"; fail "aero2d ended"; }
  sleep 0.1
done
[ -S "$socket" ] || { cat "$work/err2"; fail "no control socket"; }
sleep 1
status=$(as_user "$root/usr/bin/aero2ctl" --socket "$socket" --json status)
echo "status: $status"
python3 - "$status" "$uid" "$daemon_pid" <<'PY'
import json, os, sys
s = json.loads(sys.argv[1])
assert s["backend"].startswith("aero2"), s["backend"]
assert s["physical"] is True
assert s["state"] == "disarmed", s["state"]
assert s["amplifiers"] is False
assert s["voltage"] == 0.0
# the daemon runs as the service user
uid = int(sys.argv[2])
with open(f"/proc/{sys.argv[3]}/status") as f:
    uids = [l.split()[1:] for l in f if l.startswith("Uid:")][0]
assert all(int(u) == uid for u in uids), uids
print(f"aero2d (pid {sys.argv[3]}) runs as uid {uid}: backend {s['backend']}, {s['state']}, amplifiers off, 0 V")
PY
kill -TERM "$daemon_pid"
set +e
wait "$daemon_pid"
code=$?
set -e
daemon_pid=""
[ "$code" = 0 ] || { cat "$work/err2"; fail "SIGTERM: exit $code"; }
echo "PASS"
