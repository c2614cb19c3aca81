#!/usr/bin/env bash
# Debian packages the tests use beside Python: gcc, make and patch (genuine GRBL built for
# the host by grbl-sim; the tests bridge it to a pty in Python), socat,
# avr-gcc/avr-libc/simavr (the DAQ firmware on an emulated ATmega328P), Xvfb and Mesa
# (screenshots of .rrd files in rerun's own viewer). Installs what is missing when run
# as root with apt-get; otherwise says what is missing and carries on (those tests skip).
set -u
pkgs=(gcc make patch socat gcc-avr avr-libc simavr libsimavr-dev pkg-config xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "system packages missing (tests that need them will be skipped): ${missing[*]}"
  exit 0
fi
echo "installing system packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
{ apt-get update -qq && apt-get install -y -qq "${missing[@]}"; } >/tmp/lockup-apt.log 2>&1 \
  || echo "apt-get failed (see /tmp/lockup-apt.log); tests that need ${missing[*]} will be skipped"
exit 0
