#!/usr/bin/env bash
# Run one command inside a throw-away QEMU guest that has real SocketCAN
# interfaces vcan0 and vcan1 up, for hosts whose kernel has no CAN.
#
# Usage: scripts/vcan/run-in-guest.sh [--outdir DIR] [--] CMD [ARG...]
#
# The guest (virtme-ng, kernel cached by setup-host.sh) sees the host's
# filesystem read-only, in the caller's working directory, with the caller's
# PATH/HOME/locale/PYTHON*/STOFTSMC_* variables.  Only DIR is writable from the
# guest (--rwdir); the command's output is written there and streamed to our
# stdout as it appears.  Exit status: the command's, or 125 if the guest never
# finished it (boot failure, crash, kill).
#
# Environment:
#   STOFTSMC_VCAN_CACHE     kernel cache (default <repo>/.cache/vcan-kernel)
#   STOFTSMC_VCAN_NUMBA     the guest's numba cache, kept between runs (default <repo>/.cache/vcan-numba):
#                           in a fresh /tmp the guest compiled every kernel itself, 325 s of the first
#                           test with one host core busy. The guest compiles for NUMBA_CPU_NAME=generic
#                           (its emulated CPU is not the host's), so the host can fill this cache first:
#   STOFTSMC_VCAN_WARM_UP   a command run on the host before boot (bash -c) with the guest's
#                           NUMBA_CACHE_DIR and NUMBA_CPU_NAME=generic, e.g. one that compiles the kernels
#   STOFTSMC_VCAN_CHANNELS  interfaces to create (default "vcan0,vcan1")
#   STOFTSMC_VCAN_CPUS      guest CPUs (default 2)
#   STOFTSMC_VCAN_MEMORY    guest memory (default 2G)
#   STOFTSMC_VCAN_KVM=1     use KVM (default off: nested KVM hangs on CI hosts)
#   STOFTSMC_VCAN_VERBOSE=1 show the guest's boot console (vng -v)
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cache=${STOFTSMC_VCAN_CACHE:-$repo/.cache/vcan-kernel}
channels=${STOFTSMC_VCAN_CHANNELS:-vcan0,vcan1}

die() { echo "run-in-guest: ERROR: $*" >&2; exit 125; }

outdir=
while (( $# )); do
    case $1 in
        --outdir) outdir=${2:?--outdir needs a folder}; shift 2 ;;
        --) shift; break ;;
        -h|--help) sed -n '2,26s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit 0 ;;
        -*) die "unknown option $1" ;;
        *) break ;;
    esac
done
(( $# )) || die "no command given (usage: run-in-guest.sh [--outdir DIR] -- CMD [ARG...])"

# --- prerequisites, each with the fix in its message ----------------------
shopt -s nullglob
kernels=("$cache"/current/boot/vmlinuz-*)
shopt -u nullglob
(( ${#kernels[@]} == 1 )) \
    || die "no cached guest kernel in $cache/current (run: bash scripts/vcan/setup-host.sh)"
kernel=${kernels[0]}
kver=${kernel##*/vmlinuz-}
for tool in qemu-system-x86_64 busybox; do
    command -v "$tool" >/dev/null \
        || die "'$tool' not found (run as root: bash scripts/vcan/setup-host.sh)"
done
# vng lives in the Python venv and calls virtme-run by name, so that bin/ has
# to be on PATH; accept an activated venv too.
if ! command -v vng >/dev/null && [[ -x ${VIRTUAL_ENV:-/nonexistent}/bin/vng ]]; then
    PATH=$VIRTUAL_ENV/bin:$PATH
fi
command -v vng >/dev/null \
    || die "'vng' (virtme-ng) not on PATH (pip install -e '.[vm]' in the venv, and put its bin/ on PATH)"

if [[ -z $outdir ]]; then
    # The guest's /tmp is private: a checkout under /tmp reports through /var/tmp.
    runs=${STOFTSMC_VCAN_RUNS:-$repo/.cache/vcan-runs}
    [[ $runs != /tmp && $runs != /tmp/* ]] || runs=/var/tmp/stoftsmc-vcan-runs
    mkdir -p "$runs"
    outdir=$(mktemp -d "$runs/run.XXXXXX")
    own_outdir=1
else
    mkdir -p "$outdir"
    outdir=$(cd "$outdir" && pwd)
    own_outdir=0
fi
# The guest mounts an overlay on /tmp, so writes there never reach the host.
[[ $outdir != /tmp && $outdir != /tmp/* ]] || die "--outdir must not be under /tmp (the guest's /tmp is a private overlay)"
numba=${STOFTSMC_VCAN_NUMBA:-$repo/.cache/vcan-numba}
[[ $numba != /tmp && $numba != /tmp/* ]] || numba=/var/tmp/stoftsmc-vcan-numba
mkdir -p "$numba"
numba=$(cd "$numba" && pwd)
if [[ -n ${STOFTSMC_VCAN_WARM_UP:-} ]]; then
    t0=$SECONDS
    NUMBA_CACHE_DIR=$numba NUMBA_CPU_NAME=generic bash -c "$STOFTSMC_VCAN_WARM_UP" \
        || die "the warm-up command failed: $STOFTSMC_VCAN_WARM_UP"
    echo "run-in-guest: warm-up on the host took $((SECONDS - t0)) s"
fi
log=$outdir/guest.log
rcfile=$outdir/guest.rc
rm -f "$rcfile"
: >"$log"

# --- the guest-side script --------------------------------------------------
# Environment is not passed into the guest by virtme-ng, so export the parts a
# test run needs; declare -p quotes values safely.
env_exports=$(
    compgen -e | grep -E '^(PATH|HOME|USER|LANG|LC_[A-Z]+|TZ|TERM|COLUMNS|NO_COLOR|FORCE_COLOR|CI|VIRTUAL_ENV|PYTHON[A-Z_]*|PYTEST_[A-Z_]*|HYPOTHESIS_[A-Z_]*|STOFTSMC_[A-Z_]*)$' \
        | while read -r name; do declare -p "$name"; done
)
{
    echo '#!/bin/bash'
    echo "exec >>$(printf %q "$log") 2>&1"
    echo "trap 'echo \$? >$(printf %q "$rcfile")' EXIT"
    echo 'set -euo pipefail'
    echo "echo \"stoftsmc-vcan: guest up: kernel \$(uname -r), \$(cut -d' ' -f1 /proc/uptime) s after guest boot\""
    echo 'modprobe -a vcan can-raw can-bcm'
    echo "for ch in ${channels//,/ }; do ip link add dev \"\$ch\" type vcan; ip link set up \"\$ch\"; done"
    echo "$env_exports"
    # The guest runs its own, native vcan suite; the root fs is read-only.
    echo 'export STOFTSMC_VCAN=native STOFTSMC_VCAN_IN_GUEST=1 PYTHONDONTWRITEBYTECODE=1'
    echo "export NUMBA_CACHE_DIR=$(printf %q "$numba") NUMBA_CPU_NAME=generic"
    echo "export STOFTSMC_VCAN_CHANNELS=$(printf %q "$channels") STOFTSMC_VCAN_GUEST_KERNEL=$(printf %q "$kver")"
    echo "cd $(printf %q "$PWD")"
    printf '%q ' "$@"; echo
} >"$outdir/guest.sh"

vng_args=(-r "$kernel" --cpus "${STOFTSMC_VCAN_CPUS:-2}" --memory "${STOFTSMC_VCAN_MEMORY:-2G}"
          --rwdir "$outdir" --rwdir "$numba")
[[ ${STOFTSMC_VCAN_KVM:-0} == 1 ]] || vng_args+=(--disable-kvm)
[[ ${STOFTSMC_VCAN_VERBOSE:-0} != 1 ]] || vng_args+=(-v)

# --- boot, stream, collect ----------------------------------------------------
# Script output goes to $log, not through vng: hosts without udev (no
# /dev/virtio-ports names in the guest) make virtme-ng fall back to the serial
# console, which hides the output and loses the exit code.  vng's own stdout is
# piped, never a file: QEMU reopens a file fd from offset 0 and overwrites it.
vng "${vng_args[@]}" -- "bash $outdir/guest.sh" </dev/null 2>&1 | cat &
vng_pipe=$!
# Dies with the pipeline; -F follows the file however it is (re)written.
tail -n +1 -F -s 0.2 --pid="$vng_pipe" "$log" 2>/dev/null || true
wait "$vng_pipe" || true

if [[ -s $rcfile ]]; then
    rc=$(<"$rcfile")
else
    echo "run-in-guest: the guest did not finish the command (boot failure or crash);" \
         "rerun with STOFTSMC_VCAN_VERBOSE=1 to see its console" >&2
    rc=125
fi
(( own_outdir )) && rm -rf "$outdir"
exit "$rc"
