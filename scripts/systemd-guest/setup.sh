#!/usr/bin/env bash
# Build, once, the Debian root that `pytest -m systemd` boots in QEMU with systemd as PID 1.
#
# Usage (as root): bash scripts/systemd-guest/setup.sh
#
# Makes <repo>/.cache/systemd-root/ (gitignored):
#   root/        a debootstrap'd Debian bookworm (minbase + systemd, udev, kmod, iproute2), with
#                the guest kernel's modules and one unit, stoftsmc-guest-run.service, that runs
#                the test's script from the results share and powers the guest off
#   initrd.img   a busybox initramfs: loads the 9p/virtio/overlay modules, mounts root/ read-only
#                under a tmpfs overlay (every boot starts from the same root), mounts the shares
#                the kernel command line names, and hands over to systemd
# The kernel is the one scripts/vcan/setup-host.sh caches (it has the vcan/can modules); this
# script runs that first.  Idempotent: a second run only rebuilds the initramfs when the cached
# kernel changed.  Installs debootstrap, qemu-system-x86 and busybox-static when missing.
# Environment: STOFTSMC_SYSTEMD_ROOT (default <repo>/.cache/systemd-root),
#              STOFTSMC_DEBIAN_MIRROR (default http://deb.debian.org/debian).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
dest=${STOFTSMC_SYSTEMD_ROOT:-$repo/.cache/systemd-root}
mirror=${STOFTSMC_DEBIAN_MIRROR:-http://deb.debian.org/debian}
kcache=${STOFTSMC_VCAN_CACHE:-$repo/.cache/vcan-kernel}
# Loaded by the initramfs, in dependency order (modprobe --show-depends lists them).
initrd_modules=(virtio_pci 9pnet_virtio 9p overlay)

log() { echo "systemd-guest setup: $*"; }
die() { echo "systemd-guest setup: ERROR: $*" >&2; exit 1; }

(( EUID == 0 )) || die "run as root (debootstrap and the root's file ownership need it)"
case ${1:-} in -h|--help) sed -n '2,17s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit 0 ;; esac

missing=()
for p in debootstrap qemu-system-x86 busybox-static kmod cpio; do
    [[ $(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null) == installed ]] || missing+=("$p")
done
if (( ${#missing[@]} )); then
    log "installing ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

STOFTSMC_VCAN_CACHE=$kcache bash "$repo/scripts/vcan/setup-host.sh" --guest
kdir=$(readlink -f "$kcache/current")
kver=$(basename "$kdir")

mkdir -p "$dest"
exec 9>"$dest/.lock"
flock 9

root=$dest/root
if [[ ! -e $root/.complete ]]; then
    rm -rf "$root"
    log "debootstrap bookworm into $root (minbase + systemd)"
    debootstrap --variant=minbase --include=systemd,systemd-sysv,udev,kmod,iproute2 \
        bookworm "$root" "$mirror" >"$dest/debootstrap.log" 2>&1 \
        || die "debootstrap failed; see $dest/debootstrap.log"
    echo stoftsmc-guest >"$root/etc/hostname"
    : >"$root/etc/fstab"
    # A fixed machine id: journald keeps its files where the test looks, boot after boot.
    echo 5a0f75c1ed4a4b8b9d3f2e6c7a8b9c0d >"$root/etc/machine-id"
    # Nothing the test does not need: no getty waiting on a console, no timers.
    for u in getty@tty1.service serial-getty@ttyS0.service apt-daily.timer apt-daily-upgrade.timer \
             e2scrub_all.timer fstrim.timer systemd-timesyncd.service getty-static.service e2scrub_reap.service; do
        ln -sfn /dev/null "$root/etc/systemd/system/$u"
    done
    mkdir -p "$root/etc/systemd/journald.conf.d"
    printf '[Journal]\nStorage=persistent\nForwardToConsole=yes\nTTYPath=/dev/ttyS0\n' \
        >"$root/etc/systemd/journald.conf.d/stoftsmc-guest.conf"
    mkdir -p "$root/guest-out"
    rm -rf "$root"/var/cache/apt/archives/*.deb
    touch "$root/.complete"
fi

# The guest runs the checkout's .venv, whose interpreter may be the host's own build (pyenv):
# give the root the shared libraries that interpreter and its extension modules link against.
host_lib_packages() {
    local py base
    py=$repo/.venv/bin/python
    [[ -x $py ]] || return 0
    base=$("$py" -c 'import sys; print(sys.base_prefix)')
    { ls "$base"/bin/python3* "$base"/lib/python3*/lib-dynload/*.so
      find "$repo/.venv/lib" -name '*.so*' -type f; } | grep -v _tkinter | xargs -r ldd 2>/dev/null | awk '/=> \//{print $3}' | sort -u | xargs -r readlink -f | xargs -r dpkg -S 2>/dev/null \
        | cut -d: -f1 | sort -u | tr '\n' ' ' || true
}
libs=$(host_lib_packages)
if [[ -n $libs && $(cat "$root/.stoftsmc-libs" 2>/dev/null) != "$libs" ]]; then
    log "installing into the root: $libs"
    cp /etc/resolv.conf "$root/etc/resolv.conf"
    # shellcheck disable=SC2086
    chroot "$root" sh -c "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $libs && apt-get clean" \
        >>"$dest/debootstrap.log" 2>&1 || die "apt-get install in the root failed; see $dest/debootstrap.log"
    echo "$libs" >"$root/.stoftsmc-libs"
fi

# The test's script comes in on the results share; its exit code goes back there.
cat >"$root/etc/systemd/system/stoftsmc-guest-run.service" <<'EOF'
[Unit]
Description=stoftsmc systemd test: run /guest-out/guest.sh, then power off
After=multi-user.target
ConditionPathExists=/guest-out/guest.sh
SuccessAction=poweroff-force
FailureAction=poweroff-force

[Service]
Type=oneshot
StandardOutput=file:/guest-out/guest.log
StandardError=inherit
ExecStart=/bin/bash -c '/bin/bash /guest-out/guest.sh; echo $? >/guest-out/guest.rc'

[Install]
WantedBy=multi-user.target
EOF
ln -sfn /etc/systemd/system/stoftsmc-guest-run.service \
    "$root/etc/systemd/system/multi-user.target.wants/stoftsmc-guest-run.service"

if [[ $(cat "$dest/kernel" 2>/dev/null) != "$kver" || ! -s $dest/initrd.img ]]; then
    log "modules and initramfs for kernel $kver"
    rm -rf "$root"/lib/modules/*
    mkdir -p "$root/lib/modules"
    cp -a "$kdir/lib/modules/$kver" "$root/lib/modules/"
    work=$(mktemp -d)
    trap 'rm -rf "$work"' EXIT
    mkdir -p "$work"/{bin,dev,proc,sys,lower,rw,newroot,mods}
    cp /bin/busybox "$work/bin/busybox"
    insmods=()
    for m in "${initrd_modules[@]}"; do
        while read -r kind ko _; do
            [[ $kind == insmod ]] || continue
            name=$(basename "$ko")
            [[ -e $work/mods/$name ]] && continue
            cp "$ko" "$work/mods/$name"
            insmods+=("$name")
        done < <(modprobe -d "$kdir" -S "$kver" --show-depends "$m")
    done
    {
        echo '#!/bin/busybox sh'
        echo '/bin/busybox --install -s /bin'
        echo 'mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev'
        for name in "${insmods[@]}"; do echo "insmod /mods/$name"; done
        cat <<'EOF'
fail() { echo "stoftsmc initramfs: $*"; poweroff -f; }
o9=trans=virtio,version=9p2000.L,msize=262144
mount -t 9p -o "$o9,ro,cache=loose" root /lower || fail "cannot mount the root share"
mount -t tmpfs -o mode=0755 rw /rw && mkdir -p /rw/upper /rw/work
mount -t overlay -o lowerdir=/lower,upperdir=/rw/upper,workdir=/rw/work overlay /newroot \
    || fail "cannot mount the overlay root"
# stoftsmc.share=TAG:PATH[:ro] mounts host share TAG at PATH (the same path as on the host).
for arg in $(cat /proc/cmdline); do
    case $arg in stoftsmc.share=*) ;; *) continue ;; esac
    spec=${arg#stoftsmc.share=}; tag=${spec%%:*}; rest=${spec#*:}; path=${rest%%:*}
    opts=$o9; case $rest in *:ro) opts="$o9,ro,cache=loose" ;; esac
    mkdir -p "/newroot$path" && mount -t 9p -o "$opts" "$tag" "/newroot$path" || fail "cannot mount $tag at $path"
done
umount /proc /sys; umount /dev
exec switch_root /newroot /sbin/init
EOF
    } >"$work/init"
    chmod +x "$work/init"
    (cd "$work" && find . | cpio -o -H newc --quiet | gzip -1) >"$dest/initrd.img.new"
    mv "$dest/initrd.img.new" "$dest/initrd.img"
    ln -sfn "$kdir/boot/vmlinuz-$kver" "$dest/vmlinuz"
    echo "$kver" >"$dest/kernel"
fi
log "ready: $dest ($(du -sh "$root" | cut -f1) root, kernel $kver); run: pytest -m systemd"
