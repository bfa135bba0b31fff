#!/bin/bash
# Guest side of tests/systemd: runs as root in the QEMU guest with systemd as PID 1.
# Expects VENV (the checkout's .venv) and OUT (/guest-out, holding config.yaml) in the environment.
# Installs the units with `stoftsmc install-systemd`, lets systemd-networkd create vcan0/vcan1,
# runs simdrive as a transient unit, then drives stoftsmc.service through three runs:
#   A  start → READY → systemctl stop (controlled stop, exit 0)
#   B  start → kill -STOP the daemon → watchdog kill; the drives' heartbeat consumers time out
#   C  simdrive injects an EMCY → fault exit 1 → no restart
# Facts go to $OUT/facts as key=value lines; the host test asserts on them.
set -u
fact() { echo "$1=$2" >>"$OUT/facts"; echo "fact $1=$2"; }
step() { echo "== $(cut -d' ' -f1 /proc/uptime) s: $*"; }
elapsed() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
show() { systemctl show -p "$2" --value "$1"; }
wait_until() {   # wait_until SECONDS CMD...: poll CMD every second
    local t=$1; shift
    for ((i = 0; i < t; i++)); do "$@" && return 0; sleep 1; done
    return 1
}
not_active() { [[ $(systemctl is-active stoftsmc) != active && $(systemctl is-active stoftsmc) != activating && $(systemctl is-active stoftsmc) != deactivating ]]; }
simdrive_ready() { journalctl -q -u simdrive --since "@$1" -o cat | grep -q '^simdrive: ready'; }
start_simdrive() {   # start_simdrive [simdrive options]
    systemctl stop simdrive 2>/dev/null; systemctl reset-failed simdrive 2>/dev/null
    local t0; t0=$(date +%s)
    # Its own numba cache (the checkout is read-only here): the restarts between runs skip the compile.
    systemd-run -q --unit=simdrive -p Type=exec -E NUMBA_CACHE_DIR=/var/cache/simdrive-numba "$VENV/bin/stoftsmc" simdrive --config /etc/stoftsmc/config.yaml "$@"
    wait_until 600 simdrive_ready "$t0" || { echo "simdrive not ready"; journalctl -u simdrive -o cat | tail; }
}
: >"$OUT/facts"
fact boot_s "$(cut -d' ' -f1 /proc/uptime)"
T0=$(date +%s.%N)

step "install-systemd"
modprobe -a vcan can-raw
"$VENV/bin/stoftsmc" install-systemd --config "$OUT/config.yaml" >"$OUT/install.txt" 2>&1
fact install_rc $?
# The slow guest only (Python ~10x slower under TCG): longer start-up (first start compiles the
# kernels) and a watchdog the tick loop can keep under the host's stalls. Hardening is untouched.
mkdir -p /etc/systemd/system/stoftsmc.service.d
printf '[Service]\nTimeoutStartSec=900s\nWatchdogSec=5s\n' >/etc/systemd/system/stoftsmc.service.d/50-slow-guest.conf
systemd-analyze verify /etc/systemd/system/stoftsmc.service >"$OUT/verify.txt" 2>&1
fact verify_rc $?
udevadm control --reload
systemctl daemon-reload
systemctl enable -q --now systemd-networkd.service
wait_until 120 test -e /sys/class/net/vcan1
fact links "$(ls /sys/class/net | grep -c '^vcan[01]$')"
systemd-run -q --unit=sniffer "$VENV/bin/python" "$REPO/tests/systemd/sniffer.py" "$OUT/emcy.txt"
start_simdrive
fact setup_s "$(elapsed "$T0")"

step "A: start, READY, stop"
t=$(date +%s.%N)
systemctl start stoftsmc
fact a_start_rc $?
fact a_start_s "$(elapsed "$t")"
fact a_active "$(systemctl is-active stoftsmc)"
for l in vcan0 vcan1; do   # networkd's own state files (networkctl needs D-Bus, absent here)
    echo "$l $(grep -h '^ADMIN_STATE=' "/run/systemd/netif/links/$(cat /sys/class/net/$l/ifindex)")"
done >"$OUT/networkd-links.txt" 2>&1
sleep 3
fact a_active_after_3s "$(systemctl is-active stoftsmc)"
systemctl stop stoftsmc
fact a_result "$(show stoftsmc Result)"
fact a_exit_code "$(show stoftsmc ExecMainCode)"
fact a_exit_status "$(show stoftsmc ExecMainStatus)"
journalctl -u stoftsmc -o cat >"$OUT/journal-a.txt"
invocation_a=$(show stoftsmc InvocationID)

step "B: SIGSTOP, watchdog"
start_simdrive
systemctl start stoftsmc
fact b_active "$(systemctl is-active stoftsmc)"
pid=$(show stoftsmc MainPID)
sleep 1
tstop=$(date +%s.%N)
fact b_stop_time "$tstop"
kill -STOP "$pid"
wait_until 120 not_active
fact b_killed_after_s "$(elapsed "$tstop")"
fact b_result "$(show stoftsmc Result)"
fact b_exit_code "$(show stoftsmc ExecMainCode)"
fact b_exit_status "$(show stoftsmc ExecMainStatus)"
sleep 10
fact b_state_after_10s "$(systemctl is-active stoftsmc)"
fact b_restarts "$(show stoftsmc NRestarts)"
journalctl -u stoftsmc -o cat _SYSTEMD_INVOCATION_ID="$(show stoftsmc InvocationID)" >"$OUT/journal-b.txt"
journalctl -u stoftsmc -o cat >"$OUT/journal-b-unit.txt"

step "C: EMCY fault, no restart"
systemctl reset-failed stoftsmc
start_simdrive --inject-emcy can1:1@40
systemctl start stoftsmc
fact c_start_rc $?
wait_until 300 not_active
fact c_result "$(show stoftsmc Result)"
fact c_exit_code "$(show stoftsmc ExecMainCode)"
fact c_exit_status "$(show stoftsmc ExecMainStatus)"
sleep 10
fact c_state_after_10s "$(systemctl is-active stoftsmc)"
fact c_restarts "$(show stoftsmc NRestarts)"
fact c_mainpid "$(show stoftsmc MainPID)"

journalctl -u stoftsmc -o cat >"$OUT/journal.txt"
journalctl -u stoftsmc -o json >"$OUT/journal.json"
journalctl -u simdrive -o cat >"$OUT/journal-simdrive.txt"
journalctl -b -o short-monotonic >"$OUT/journal-all.txt"
systemctl stop sniffer simdrive
fact total_s "$(cut -d' ' -f1 /proc/uptime)"
step "done"
