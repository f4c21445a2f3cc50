#!/usr/bin/env bash
# make hil-vcan: run the SocketCAN-marked HIL tests on a real kernel CAN stack.
#
# 1. If this host has (or can create) vcan0, run pytest here.
# 2. Otherwise boot a Debian kernel under qemu (TCG, never KVM) with the
#    host's / shared read-only over 9p, create vcan0 in the guest and run the
#    same tests there with this checkout's own .venv. See hil/vcan/README.md.
#
# Environment:
#   HIL_VCAN_TIMEOUT      seconds the VM may run in total (default 2700)
#   HIL_VCAN_FORCE_VM=1   use the VM even if the host has vcan0
#   HIL_VCAN_PYTEST_ARGS  extra pytest arguments (word-split), e.g. "-k smoke -x"
#   HIL_VCAN_OUT          results folder (default: a fresh temporary folder)
#   HIL_VCAN_CACHE        kernel+initrd cache (default ${XDG_CACHE_HOME:-~/.cache}/woodctl-vm)
#   HIL_VCAN_CYCLE_MS     WOODCTL_CYCLE_MS in the guest (default 20)
set -euo pipefail

log() { printf 'hil-vcan: %s\n' "$*" >&2; }
die() { log "error: $*"; exit 1; }

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd -P)
cd "$REPO"
VPY="$REPO/.venv/bin/python"
[ -x "$VPY" ] || die "$VPY missing: run 'make venv' first"

TIMEOUT=${HIL_VCAN_TIMEOUT:-2700}
case $TIMEOUT in ''|*[!0-9]*) die "HIL_VCAN_TIMEOUT=$TIMEOUT is not a whole number of seconds" ;; esac
EXTRA_ARGS=()
read -r -a EXTRA_ARGS <<<"${HIL_VCAN_PYTEST_ARGS:-}" || true

OUT=${HIL_VCAN_OUT:-}
if [ -z "$OUT" ]; then
    OUT=$(mktemp -d "${TMPDIR:-/tmp}/woodctl-hil-vcan.XXXXXX")
fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd -P)
rm -f "$OUT"/status "$OUT"/junit.xml "$OUT"/pytest.log "$OUT"/console.log "$OUT"/env

# Summarise junit.xml as "N passed, N failed, N skipped"; exit 1 unless at
# least one test passed and none failed or errored.
summarise() {
    "$VPY" - "$1" <<'EOF'
import sys
import xml.etree.ElementTree as ET
try:
    root = ET.parse(sys.argv[1]).getroot()
except (OSError, ET.ParseError) as exc:
    print(f"hil-vcan: cannot read {sys.argv[1]}: {exc}", file=sys.stderr)
    sys.exit(1)
suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
failed = n["failures"] + n["errors"]
passed = n["tests"] - failed - n["skipped"]
print(f"{passed} passed, {failed} failed, {n['skipped']} skipped")
sys.exit(0 if passed > 0 and failed == 0 else 1)
EOF
}

# ---------------------------------------------------------------- 1. host
host_has_vcan() {
    [ "${HIL_VCAN_FORCE_VM:-0}" = 1 ] && return 1
    if [ ! -e /sys/class/net/vcan0 ]; then
        ip link add dev vcan0 type vcan >/dev/null 2>&1 || return 1
    fi
    ip link set up vcan0 >/dev/null 2>&1 || true
    [ -e /sys/class/net/vcan0 ]
}

if host_has_vcan; then
    log "host has vcan0: running the socketcan tests here"
    rc=0
    "$VPY" -m pytest -q -m socketcan hil --junitxml="$OUT/junit.xml" \
        "${EXTRA_ARGS[@]+"${EXTRA_ARGS[@]}"}" || rc=$?
    [ "$rc" = 5 ] && log "pytest collected no socketcan test"
    [ "$rc" = 0 ] || exit "$rc"
    summarise "$OUT/junit.xml"
    exit $?
fi

# ---------------------------------------------------------------- 2. tools
log "host has no vcan0: using a qemu guest (results in $OUT)"

find_kernel() {
    # newest /boot/vmlinuz-* whose modules include vcan and 9p
    local k kv best=
    for k in /boot/vmlinuz-*; do
        [ -f "$k" ] || continue
        kv=${k#/boot/vmlinuz-}
        compgen -G "/lib/modules/$kv/kernel/drivers/net/can/vcan.ko*" >/dev/null || continue
        compgen -G "/lib/modules/$kv/kernel/fs/9p/9p.ko*" >/dev/null || continue
        best="$best$kv"$'\n'
    done
    printf '%s' "$best" | sort -V | tail -n 1
}

need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
command -v mkinitramfs >/dev/null || need+=(initramfs-tools)
command -v modprobe >/dev/null || need+=(kmod)
command -v ip >/dev/null || need+=(iproute2)
[ -n "$(find_kernel)" ] || need+=(linux-image-amd64)
if [ "${#need[@]}" -gt 0 ]; then
    [ "$(id -u)" = 0 ] || die "missing ${need[*]}: install them (apt-get install ${need[*]}) or run as root"
    log "installing ${need[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq </dev/null >"$OUT/apt.log" 2>&1 || { tail -n 20 "$OUT/apt.log" >&2; die "apt-get update failed"; }
    apt-get install -y -qq --no-install-recommends "${need[@]}" </dev/null >>"$OUT/apt.log" 2>&1 \
        || { tail -n 30 "$OUT/apt.log" >&2; die "apt-get install ${need[*]} failed"; }
fi
KVER=$(find_kernel)
[ -n "$KVER" ] || die "no /boot/vmlinuz-* with vcan and 9p modules found"

# ---------------------------------------------------------------- 3. kernel + initrd cache
RECIPE=1   # bump when the initrd recipe below changes
CACHE=${HIL_VCAN_CACHE:-${XDG_CACHE_HOME:-${HOME:-/root}/.cache}/woodctl-vm}
stamp=$(stat -c '%s-%Y' "/boot/vmlinuz-$KVER")
VMDIR="$CACHE/$KVER-$stamp-r$RECIPE"
if [ ! -s "$VMDIR/initrd.img" ] || [ ! -s "$VMDIR/vmlinuz" ]; then
    log "building initrd with 9p for $KVER (once; cached in $VMDIR)"
    t0=$SECONDS
    mkdir -p "$CACHE"
    tmp=$(mktemp -d "$CACHE/build.XXXXXX")
    cp -a /etc/initramfs-tools "$tmp/conf"
    # only the modules we list: a small initrd unpacks fast under emulation
    sed -i 's/^MODULES=.*/MODULES=list/' "$tmp/conf/initramfs.conf"
    printf '%s\n' virtio_pci 9pnet 9pnet_virtio 9p >>"$tmp/conf/modules"
    mkinitramfs -d "$tmp/conf" -o "$tmp/initrd.img" "$KVER" >"$tmp/mkinitramfs.log" 2>&1 \
        || { tail -n 30 "$tmp/mkinitramfs.log" >&2; die "mkinitramfs failed"; }
    cp "/boot/vmlinuz-$KVER" "$tmp/vmlinuz"
    rm -rf "$VMDIR"
    mkdir -p "$VMDIR"
    mv "$tmp/vmlinuz" "$tmp/initrd.img" "$VMDIR/"
    rm -rf "$tmp"
    log "initrd built in $((SECONDS - t0)) s"
fi

# ---------------------------------------------------------------- 4. boot
INIT="$REPO/hil/vcan/guest-init.sh"
[ -x "$INIT" ] || die "$INIT is not executable"
case "$REPO$OUT" in *[[:space:]]*) die "paths with spaces cannot go on the kernel command line: $REPO" ;; esac

{
    printf 'REPO=%q\n' "$REPO"
    printf 'CYCLE_MS=%q\n' "${HIL_VCAN_CYCLE_MS:-20}"
    printf 'PYTEST_ARGS=('
    [ "${#EXTRA_ARGS[@]}" -gt 0 ] && printf '%q ' "${EXTRA_ARGS[@]}"
    printf ')\n'
} >"$OUT/env"

CONSOLE="$OUT/console.log"
log "booting $KVER under qemu (TCG; time limit ${TIMEOUT} s; console: $CONSOLE)"
t_boot=$SECONDS
qrc=0
# -cpu max: numpy wheels need x86-64-v2 (SSE4.2, POPCNT); TCG's default
#   qemu64 CPU lacks it and numpy dies with SIGILL (pytest exit 132).
# cache=loose on the read-only root halves Python import time in the guest.
# stdin is /dev/null and the console goes to a file: never blocks without a TTY.
timeout --kill-after=15 "$TIMEOUT" qemu-system-x86_64 \
    -accel tcg,thread=multi -cpu max -smp 2 -m 2048 \
    -nodefaults -display none -no-reboot \
    -serial "file:$CONSOLE" -monitor none \
    -kernel "$VMDIR/vmlinuz" -initrd "$VMDIR/initrd.img" \
    -append "root=hostroot rootfstype=9p rootflags=trans=virtio,version=9p2000.L,msize=262144,cache=loose ro console=ttyS0 init=$INIT quiet panic=-1" \
    -virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap" \
    -virtfs "local,path=$OUT,mount_tag=out,security_model=none" \
    </dev/null >"$OUT/qemu.log" 2>&1 || qrc=$?
elapsed=$((SECONDS - t_boot))

# ---------------------------------------------------------------- 5. results
[ -s "$OUT/pytest.log" ] && cat "$OUT/pytest.log"
if [ "$qrc" = 124 ] || [ "$qrc" = 137 ]; then
    log "the VM did not finish within ${TIMEOUT} s (HIL_VCAN_TIMEOUT)"
fi
if [ ! -s "$OUT/status" ]; then
    log "no status file from the guest (qemu exit $qrc after ${elapsed} s); last console lines:"
    tail -n 40 "$CONSOLE" >&2 2>/dev/null || true
    [ -s "$OUT/qemu.log" ] && { log "qemu said:"; tail -n 20 "$OUT/qemu.log" >&2; }
    exit 1
fi
status=$(tr -dc '0-9' <"$OUT/status")
grep -E '^hil-vcan-guest: (boot|pytest)' "$CONSOLE" >&2 2>/dev/null || true
log "VM ran ${elapsed} s; guest pytest exit status ${status:-?}"
if [ "$status" = 5 ]; then
    log "pytest collected no socketcan test"
    exit 1
fi
src=0
summarise "$OUT/junit.xml" || src=$?
if [ "$status" != 0 ]; then
    exit "${status:-1}"
fi
exit "$src"
