#!/usr/bin/env bash
# The real SocketCAN test: boots Debian's stock kernel under qemu (TCG) with an initramfs that
# loads can, can-raw, can-dev and vcan, creates vcan0, captures it with candump, and runs the
# statically linked `tests/vcan.rs` binary. Then checks the guest's test result and decodes
# the capture with the DBC (cantools), comparing it with what the sender reported sending.
#
# Needs: qemu-system-x86_64, busybox-static, can-utils (install-tools.sh), apt-get download
# access to the Debian archive, and python with cantools in $FITAM_PYTHON (default
# /tmp/fitam-venv/bin/python). Downloads are cached in $FITAM_VCAN_CACHE.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cache=${FITAM_VCAN_CACHE:-/tmp/fitam-vcan-cache}
python=${FITAM_PYTHON:-/tmp/fitam-venv/bin/python}
work=$(mktemp -d /tmp/fitam-vcan.XXXXXX)
trap 'rm -rf "$work"' EXIT
mkdir -p "$cache"
t_start=$(date +%s%N)

# 1. Kernel and modules from Debian's linux-image package (the host kernel has no CAN).
pkg=${FITAM_KERNEL_PKG:-$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-/{print $2; exit}')}
[ -n "$pkg" ] || { echo "error: cannot resolve the linux-image package (apt-get update?)" >&2; exit 1; }
kdir="$cache/$pkg"
if [ ! -f "$kdir/.done" ]; then
  rm -rf "$kdir" && mkdir -p "$kdir/deb"
  (cd "$kdir/deb" && apt-get download -q "$pkg" >/dev/null 2>&1)
  dpkg-deb -x "$kdir"/deb/*.deb "$kdir/root"
  touch "$kdir/.done"
fi
vmlinuz=$(ls "$kdir"/root/boot/vmlinuz-* | head -1)
kver=${vmlinuz##*/vmlinuz-}
mods="$kdir/root/lib/modules/$kver/kernel"
echo "kernel: $pkg ($kver)"

# 2. The test binary, statically linked so the initramfs needs no libc. Its own build of the
#    dependencies (--target keeps RUSTFLAGS off build scripts and proc macros), unoptimised and
#    without debug info to keep this step short.
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$repo/target}
test_bin=$(cd "$repo" && RUSTFLAGS="-C target-feature=+crt-static" cargo test -q -p firmware-bridge --test vcan \
  --config 'profile.dev.package."*".opt-level=0' --config 'profile.dev.debug=0' \
  --no-run --target x86_64-unknown-linux-gnu --message-format=json 2>/dev/null \
  | "$python" -c 'import json,sys; print([m["executable"] for m in map(json.loads, sys.stdin) if m.get("executable")][-1])')
file "$test_bin" | grep -q -E "statically linked|static-pie linked" || { echo "error: $test_bin is not static" >&2; exit 1; }

# 3. initramfs: busybox, the modules, candump with its shared libraries, the test, /init.
root="$work/initramfs"
mkdir -p "$root"/{bin,sbin,proc,sys,dev,tmp,lib/modules,lib64,lib/x86_64-linux-gnu}
cp /bin/busybox "$root/bin/busybox"
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
  src=$(ls "$mods/$m"* | head -1)
  case "$src" in
    *.xz) xz -dc "$src" >"$root/lib/modules/$(basename "${m}")" ;;
    *.zst) zstd -qdc "$src" >"$root/lib/modules/$(basename "${m}")" ;;
    *) cp "$src" "$root/lib/modules/" ;;
  esac
done
cp "$(command -v candump)" "$root/bin/candump"
for lib in $(ldd "$(command -v candump)" | grep -o '/[^ ]*'); do cp -L "$lib" "$root$lib"; done
cp "$test_bin" "$root/bin/vcan-test"
cat >"$root/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
for m in can-dev can can-raw vcan; do insmod /lib/modules/$m.ko || echo "insmod $m failed"; done
ip link add dev vcan0 type vcan && ip link set vcan0 up
candump -L vcan0 >/tmp/candump.log 2>/tmp/candump.err &
dump=$!
sleep 0.2
echo "=== vcan-test start (uptime $(cut -d' ' -f1 /proc/uptime) s)"
/bin/vcan-test --test-threads=1 --nocapture
echo "=== vcan-test rc=$?"
sleep 0.2; kill $dump; sleep 0.1
echo "=== candump begin"; cat /tmp/candump.log; echo "=== candump end"
cat /tmp/candump.err
poweroff -f
INIT
chmod +x "$root/init"
(cd "$root" && find . | busybox cpio -o -H newc 2>/dev/null | gzip -1) >"$work/initrd.gz"
echo "initramfs: $(du -h "$work/initrd.gz" | cut -f1)"

# 4. Boot. TCG: this host's KVM cannot run a stock kernel.
t_qemu=$(date +%s%N)
timeout 240 qemu-system-x86_64 -accel tcg -cpu max -m 512 -smp 1 -nographic -no-reboot \
  -kernel "$vmlinuz" -initrd "$work/initrd.gz" -append "console=ttyS0 quiet panic=-1" \
  </dev/null >"$work/console.log" 2>&1 || echo "qemu exited with $?"
t_end=$(date +%s%N)
tr -d '\r' <"$work/console.log" >"$work/console.txt"
out=${FITAM_VCAN_OUT:-$cache/last-run}
mkdir -p "$out" && cp "$work/console.txt" "$out/console.txt"
sed -n '/=== vcan-test start/,/=== vcan-test rc=/p' "$work/console.txt" | grep -v '^SENT ' || true
grep -oE 'SENT [0-9a-f]{3} [0-9a-f]{16}' "$work/console.txt" >"$out/sent.txt" || true
sed -n '/=== candump begin/,/=== candump end/p' "$work/console.txt" | grep -v '^===' >"$out/candump.log" || true
echo "qemu wall $(( (t_end - t_qemu) / 1000000 )) ms, whole script $(( (t_end - t_start) / 1000000 )) ms"

# 5. Verdict.
grep -q '^=== vcan-test rc=0$' "$work/console.txt" || { echo "error: the vcan test failed in the guest (console: $out/console.txt)" >&2; exit 1; }
grep -q 'test result: ok. 3 passed' "$work/console.txt" || { echo "error: not all 3 vcan tests ran and passed" >&2; exit 1; }
if grep -q '^skipped: no CAN' "$work/console.txt"; then echo "error: the guest had no CAN" >&2; exit 1; fi
echo "sender frames recorded: $(wc -l <"$out/sent.txt"); candump lines: $(wc -l <"$out/candump.log")"
"$python" "$here/../dbc/check_dbc.py" capture "$out/candump.log" "$out/sent.txt"
echo "vcan test passed (artifacts in $out)"
