#!/usr/bin/env bash
# Prepare this host for `pytest -m vcan`.
#
# Where the running kernel has the vcan module, only kmod + iproute2 are
# needed (the test session creates vcan0/vcan1 itself).  Otherwise this
# installs QEMU + busybox and caches a Debian generic kernel with a trimmed
# module tree for scripts/vcan/run-in-guest.sh (a Debian kernel booted with virtme-ng under QEMU TCG).
# Nothing is installed into /boot.  Idempotent: a second run is a fast no-op.
#
# Usage: bash scripts/vcan/setup-host.sh [--guest]
#   --guest                 prepare the QEMU guest even if native vcan exists
# Environment:
#   STOFTSMC_VCAN=guest     same as --guest
#   STOFTSMC_VCAN_CACHE     kernel cache folder (default <repo>/.cache/vcan-kernel)
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cache=${STOFTSMC_VCAN_CACHE:-$repo/.cache/vcan-kernel}
want_guest=0
[[ ${STOFTSMC_VCAN:-auto} == guest ]] && want_guest=1
for arg in "$@"; do
    case $arg in
        --guest) want_guest=1 ;;
        -h|--help) sed -n '2,15s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit 0 ;;
        *) echo "setup-host.sh: unknown argument: $arg" >&2; exit 2 ;;
    esac
done

# Modules the guest needs: virtme-ng's 9p/virtiofs root and console (the
# Debian kernel builds them as modules), overlay for its /tmp, and CAN.
# Copying only these (plus dependencies) cuts the tree from ~400 MB to ~11 MB
# and skips ~17 s of udev coldplug at every boot.
guest_modules=(9p 9pnet_virtio virtiofs virtio_pci virtio_mmio virtio_console
               overlay vcan can-raw can-bcm)

log() { echo "setup-host: $*"; }
die() { echo "setup-host: ERROR: $*" >&2; exit 1; }

apt_updated=0
apt_update() {
    if (( ! apt_updated )); then
        log "apt-get update"
        apt-get update -qq
        apt_updated=1
    fi
}

install_packages() {
    local missing=() p
    for p in "$@"; do
        [[ $(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null) == installed ]] \
            || missing+=("$p")
    done
    (( ${#missing[@]} )) || return 0
    (( EUID == 0 )) || die "packages missing: ${missing[*]} (run as root, or: sudo apt-get install --no-install-recommends ${missing[*]})"
    apt_update
    log "installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

native_vcan_available() {
    # An existing interface, a loaded module, or a module file for this kernel.
    local kver mdir
    kver=$(uname -r)
    mdir=/lib/modules/$kver
    [[ -e /sys/class/net/vcan0 || -d /sys/module/vcan ]] && return 0
    [[ -r $mdir/modules.dep ]] && grep -q '/vcan\.ko' "$mdir/modules.dep" && return 0
    [[ -r $mdir/modules.builtin ]] && grep -q '/vcan\.ko' "$mdir/modules.builtin" && return 0
    return 1
}

# The generic flavour: -cloud-amd64 has neither CAN nor 9p.  The version
# moves with security updates and old .debs vanish, so always resolve it.
resolve_kernel_version() {
    { apt-cache depends linux-image-amd64 2>/dev/null || true; } \
        | sed -n 's/^ *Depends: linux-image-\([0-9].*-amd64\)$/\1/p' | head -n1
}

build_kernel_cache() {
    local ver=$1 work deb full trim m deps line ko rel
    work=$(mktemp -d "$cache/.build.XXXXXX")
    build_dir=$work
    # Clean up a half-built tree on any exit path, including die().
    trap 'rm -rf "${build_dir:-}"' EXIT
    # apt-get download drops privileges to _apt when root; let it write here.
    chmod 0777 "$work"
    log "downloading linux-image-$ver"
    (cd "$work" && apt-get download -qq "linux-image-$ver") \
        || die "apt-get download linux-image-$ver failed (stale apt lists? run apt-get update)"
    deb=$(ls "$work"/linux-image-"$ver"_*.deb)
    full=$work/full
    trim=$work/$ver
    log "unpacking $(basename "$deb")"
    dpkg -x "$deb" "$full"
    depmod -b "$full" "$ver"   # the .deb ships no modules.dep

    mkdir -p "$trim/boot" "$trim/lib/modules/$ver"
    cp "$full/boot/vmlinuz-$ver" "$trim/boot/"
    for f in modules.builtin modules.builtin.modinfo modules.order; do
        cp "$full/lib/modules/$ver/$f" "$trim/lib/modules/$ver/"
    done
    for m in "${guest_modules[@]}"; do
        deps=$(modprobe -d "$full" -S "$ver" --show-depends "$m") \
            || die "module $m not found in linux-image-$ver"
        # Lines are "insmod /path/x.ko [params]" or "builtin x".
        while read -r line; do
            [[ $line == insmod\ * ]] || continue
            ko=${line#insmod }; ko=${ko%% *}
            rel=${ko#"$full"/}
            mkdir -p "$trim/$(dirname "$rel")"
            [[ -e $trim/$rel ]] || cp "$full/$rel" "$trim/$rel"
        done <<<"$deps"
    done
    depmod -b "$trim" "$ver"
    touch "$trim/.complete"

    # Swap in the new tree, point "current" at it, drop older kernels.
    rm -rf "${cache:?}/$ver"
    mv "$trim" "$cache/$ver"
    ln -sfn "$ver" "$cache/current"
    find "$cache" -mindepth 1 -maxdepth 1 -type d ! -name "$ver" ! -name '.build.*' \
        -exec rm -rf {} +
    log "kernel $ver cached in $cache/$ver ($(du -sh "$cache/$ver" | cut -f1), $(find "$cache/$ver" -name '*.ko*' | wc -l) modules)"
}

main() {
    if (( ! want_guest )) && native_vcan_available; then
        install_packages kmod iproute2
        log "native vcan available in kernel $(uname -r); no QEMU guest needed"
        return 0
    fi

    install_packages qemu-system-x86 busybox-static kmod iproute2

    mkdir -p "$cache"
    # Two CI jobs sharing a cache must not build it at the same time.
    exec 9>"$cache/.lock"
    flock 9

    local ver
    ver=$(resolve_kernel_version)
    if [[ -z $ver || ! -e $cache/$ver/.complete ]]; then
        # Fresh lists before downloading: the cached .deb name may be gone.
        apt_update
        ver=$(resolve_kernel_version)
        [[ -n $ver ]] || die "cannot resolve linux-image-amd64 with apt-cache depends (is this Debian/Ubuntu with bookworm-style kernels?)"
    fi
    if [[ -e $cache/$ver/.complete ]]; then
        ln -sfn "$ver" "$cache/current"
        log "kernel $ver already cached in $cache/$ver"
    else
        rm -rf "$cache"/.build.*   # leftovers of a killed run; we hold the lock
        build_kernel_cache "$ver"
    fi

    # virtme-ng (vng) is not checked here: it belongs to the test venv, which
    # the tests find by sys.executable and name in their error if it is missing.
    log "QEMU guest ready: run 'pytest -m vcan'"
}

main
