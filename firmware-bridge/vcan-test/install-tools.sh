#!/usr/bin/env bash
# Installs what the vcan test needs on Debian 12: qemu-system-x86_64, busybox-static, can-utils.
# bookworm's qemu-system-x86 (7.2) would make apt remove a newer qemu-utils from backports, so
# when qemu-utils is already a backports build we install both from bookworm-backports through
# a temporary source, removed afterwards. Skips whatever is already present.
set -euo pipefail
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
[ -x /bin/busybox ] && /bin/busybox --list 2>/dev/null | grep -qx cpio || need+=(busybox-static)
command -v candump >/dev/null || need+=(can-utils)
if [ ${#need[@]} -eq 0 ]; then
  echo "vcan tools already installed"
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
qemu_utils=$(dpkg-query -W -f='${Version}' qemu-utils 2>/dev/null || true)
if [[ " ${need[*]} " == *" qemu-system-x86 "* && "$qemu_utils" == *bpo12* ]]; then
  src=/etc/apt/sources.list.d/fitam-tmp-backports.list
  trap 'rm -f "$src"; apt-get update -qq || true' EXIT
  echo "deb http://deb.debian.org/debian bookworm-backports main" >"$src"
  apt-get update -qq
  # qemu-system-x86 from backports, matching the installed qemu-utils; the rest from bookworm.
  apt-get install -y -qq --no-install-recommends -t bookworm-backports qemu-system-x86 qemu-utils >/dev/null
  rest=("${need[@]/qemu-system-x86}")
  rest=(${rest[@]})
  [ ${#rest[@]} -eq 0 ] || apt-get install -y -qq --no-install-recommends "${rest[@]}" >/dev/null
else
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
echo "installed: ${need[*]}; qemu-utils $(dpkg-query -W -f='${Version}' qemu-utils 2>/dev/null || echo none)"
