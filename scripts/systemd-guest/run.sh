#!/usr/bin/env bash
# Boot the systemd guest (built by setup.sh) once and run OUTDIR/guest.sh in it as root.
#
# Usage: scripts/systemd-guest/run.sh OUTDIR
#
# QEMU (TCG, no KVM) boots the cached Debian kernel with systemd as PID 1 on a throw-away
# overlay of .cache/systemd-root/root.  Shared from the host, at the same paths: the checkout
# (read-only), the interpreter prefix of its .venv when that lies outside the checkout
# (read-only, e.g. /root/.pyenv/versions/X), and OUTDIR (read-write, as /guest-out).
# stoftsmc-guest-run.service runs /guest-out/guest.sh after multi-user.target, writes its
# output to /guest-out/guest.log and its exit code to /guest-out/guest.rc, and powers off.
# The console (kernel + journal) goes to OUTDIR/console.log.  Exit status: the script's, or
# 125 if the guest never finished it.
# Environment: STOFTSMC_SYSTEMD_ROOT (default <repo>/.cache/systemd-root),
#   STOFTSMC_SYSTEMD_CPUS (2), STOFTSMC_SYSTEMD_MEMORY (2G), STOFTSMC_SYSTEMD_TIMEOUT (s, 2700:
#   runs A-C and the two arms took 1000 + 450 s under load).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
dest=${STOFTSMC_SYSTEMD_ROOT:-$repo/.cache/systemd-root}
out=$(cd "${1:?usage: run.sh OUTDIR}" && pwd)
die() { echo "systemd-guest run: ERROR: $*" >&2; exit 125; }
[[ -s $dest/initrd.img && -e $dest/root/.complete ]] \
    || die "no guest root in $dest (run as root: bash scripts/systemd-guest/setup.sh)"
[[ -s $out/guest.sh ]] || die "no $out/guest.sh to run"
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 missing (run scripts/systemd-guest/setup.sh)"

shares=("repo:$repo:ro")
if [[ -x $repo/.venv/bin/python ]]; then
    base=$("$repo/.venv/bin/python" -c 'import sys; print(sys.base_prefix)')
    [[ $base == "$repo" || $base == "$repo"/* || $base == /usr ]] || shares+=("pyenv:$base:ro")
fi
shares+=("out:/guest-out")
args=(-machine q35,accel=tcg -cpu max -smp "${STOFTSMC_SYSTEMD_CPUS:-2}" -m "${STOFTSMC_SYSTEMD_MEMORY:-2G}"
      -kernel "$dest/vmlinuz" -initrd "$dest/initrd.img" -display none -no-reboot -monitor none
      -serial "file:$out/console.log" -nic none
      -fsdev "local,id=root,path=$dest/root,security_model=passthrough,readonly=on"
      -device virtio-9p-pci,fsdev=root,mount_tag=root)
cmdline="console=ttyS0 panic=-1 loglevel=4 systemd.show_status=0 rw"
for s in "${shares[@]}"; do
    IFS=: read -r tag path mode <<<"$s"
    host=$path; [[ $tag == out ]] && host=$out
    ro=; [[ $mode == ro ]] && ro=,readonly=on
    args+=(-fsdev "local,id=$tag,path=$host,security_model=none$ro" -device "virtio-9p-pci,fsdev=$tag,mount_tag=$tag")
    cmdline+=" stoftsmc.share=$tag:$path${mode:+:$mode}"
done
rm -f "$out/guest.rc"
timeout --foreground "${STOFTSMC_SYSTEMD_TIMEOUT:-2700}" qemu-system-x86_64 "${args[@]}" -append "$cmdline" </dev/null || true
[[ -s $out/guest.rc ]] || die "the guest did not finish $out/guest.sh (see $out/console.log)"
exit "$(<"$out/guest.rc")"
