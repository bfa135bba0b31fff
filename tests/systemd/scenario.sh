#!/bin/bash
# Guest side of tests/systemd: runs as root in the QEMU guest with systemd as PID 1.
# Expects VENV (the checkout's .venv) and OUT (/guest-out, holding config.yaml) in the environment.
# Installs the units with `stoftsmc install-systemd`, lets systemd-networkd create vcan0/vcan1,
# runs simdrive as a transient unit, then drives stoftsmc.service through three runs:
#   A  start → READY → systemctl stop (controlled stop, exit 0)
#   B  start → kill -STOP the daemon → watchdog kill; the drives' heartbeat consumers time out
#   C  simdrive injects an EMCY → fault exit 1 → no restart
# and then two arms with command ports (install-systemd --instance a and b, OUT/a.yaml on
# vcan0/vcan1 and OUT/b.yaml on vcan2/vcan3, each with its own simdrive):
#   D  only the sockets started; a client's connection starts each service (socket activation),
#      state from both at once, a non-operator refused, an operator by group, shutdown of b over
#      its socket. The replies go verbatim to $OUT/port-*.jsonl.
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
simdrive_ready() { journalctl -q -u "${2:-simdrive}" --since "@$1" -o cat | grep -q '^simdrive: ready'; }
simdrive_unit() {   # simdrive_unit UNIT CONFIG [simdrive options]: the simulated drives of one arm
    local unit=$1 config=$2; shift 2
    systemctl stop "$unit" 2>/dev/null; systemctl reset-failed "$unit" 2>/dev/null
    local t0; t0=$(date +%s)
    # Its own numba cache (the checkout is read-only here): the restarts between runs skip the compile.
    systemd-run -q --unit="$unit" -p Type=exec -E NUMBA_CACHE_DIR=/var/cache/simdrive-numba "$VENV/bin/stoftsmc" simdrive --config "$config" "$@"
    wait_until 600 simdrive_ready "$t0" "$unit" || { echo "$unit not ready"; journalctl -u "$unit" -o cat | tail; }
}
start_simdrive() { simdrive_unit simdrive /etc/stoftsmc/config.yaml "$@"; }   # start_simdrive [simdrive options]
inactive() { [[ $(systemctl is-active "$1") == inactive || $(systemctl is-active "$1") == failed ]]; }
port() { "$VENV/bin/python" "$REPO/tests/systemd/port_client.py" "$@"; }   # port OUT REQUESTS (JSON)
watch_stop() {   # watch_stop UNIT: twice a second until UNIT is inactive, its main PID and each process of its cgroup
    local cg=$(show "$1" ControlGroup) procs=
    for root in /sys/fs/cgroup /sys/fs/cgroup/unified /sys/fs/cgroup/systemd; do   # v2, hybrid, v1
        [[ -e $root$cg/cgroup.procs ]] && { procs=$root$cg/cgroup.procs; break; }
    done
    echo "cgroup ${procs:-of $cg not found}"
    while ! inactive "$1"; do
        local line; line="$(cut -d' ' -f1 /proc/uptime) main=$(show "$1" MainPID) "
        for pid in $(cat "$procs" 2>/dev/null); do
            line+="$pid $(tr '\0' ' ' 2>/dev/null <"/proc/$pid/cmdline");"
        done
        echo "$line"
        sleep 0.5
    done
}
: >"$OUT/facts"
fact boot_s "$(cut -d' ' -f1 /proc/uptime)"
T0=$(date +%s.%N)

step "install-systemd"
modprobe -a vcan can-raw
"$VENV/bin/stoftsmc" install-systemd --config "$OUT/config.yaml" >"$OUT/install.txt" 2>&1
fact install_rc $?
# The slow guest only (Python ~10x slower under TCG, more with a host core busy): longer start-up
# (first start compiles the kernels), a watchdog the tick loop can keep under the host's stalls, and
# a longer stop. The stop, from a port's shutdown to the process's exit, took 1.1 s on the host (12 s
# run at 1 kHz: hold, brakes, ramp 0.65 s, report 0.44 s); the guest at a loaded host's speed overran
# the unit's 10 s (seen: systemd killed it, result 'timeout'). TimeoutAbortSec (a watchdog kill's
# wait, TimeoutStopSec's unless set) stays the unit's 10 s. Hardening is untouched.
SLOW_GUEST='[Service]\nTimeoutStartSec=900s\nWatchdogSec=5s\nTimeoutStopSec=60s\nTimeoutAbortSec=10s\n'
mkdir -p /etc/systemd/system/stoftsmc.service.d
printf "$SLOW_GUEST" >/etc/systemd/system/stoftsmc.service.d/50-slow-guest.conf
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
systemctl stop simdrive

step "D: two arms, command ports by socket activation"
# The socket's group lets viewer and op connect; control.operators of a.yaml/b.yaml is
# [uid:0, group:armops]: op is an operator by its supplementary group, viewer is none.
groupadd --system stoftsmc; groupadd --system armops
useradd --system --no-create-home -G stoftsmc viewer
useradd --system --no-create-home -G stoftsmc,armops op
chmod 755 /root     # the venv's interpreter is shared under /root: let viewer and op run it
for i in a b; do
    "$VENV/bin/stoftsmc" install-systemd --instance "$i" --config "$OUT/$i.yaml" >"$OUT/install-$i.txt" 2>&1
    fact "d_install_${i}_rc" $?
done
mkdir -p /etc/systemd/system/stoftsmc@.service.d
printf "$SLOW_GUEST" >/etc/systemd/system/stoftsmc@.service.d/50-slow-guest.conf
# The single-arm unit's /var/log/stoftsmc is a symlink into private/ (DynamicUser=); the instances'
# LogsDirectory=stoftsmc/%i needs it as a folder (a PC has one kind of unit or the other, not both).
rm -f /var/log/stoftsmc
systemctl daemon-reload
systemctl restart systemd-networkd        # creates vcan2/vcan3 from b's .netdev files
wait_until 120 test -e /sys/class/net/vcan3
fact d_links "$(ls /sys/class/net | grep -c '^vcan[0-3]$')"
simdrive_unit simdrive-a /etc/stoftsmc/a.yaml
simdrive_unit simdrive-b /etc/stoftsmc/b.yaml
systemctl start stoftsmc@a.socket stoftsmc@b.socket
fact d_socket_rc $?
for i in a b; do
    fact "d_sock_$i" "$(stat -c '%a:%U:%G:%F' "/run/stoftsmc/$i.sock")"
    fact "d_${i}_before" "$(systemctl is-active "stoftsmc@$i.service")"
done
# A client's connection starts a's service (it answers once the drives are enabled); b stays down
# until its own socket is used. Started one after the other: two start-ups at once on the guest's
# two TCG CPUs timed out SDO transfers (seen), which says nothing about socket activation.
t=$(date +%s.%N)
port "$OUT/port-a.jsonl" '[["/run/stoftsmc/a.sock", "hello"]]'
fact d_a_rc $?
fact d_a_start_s "$(elapsed "$t")"
fact d_b_while_a "$(systemctl is-active stoftsmc@b.service)"
t=$(date +%s.%N)
port "$OUT/port-b.jsonl" '[["/run/stoftsmc/b.sock", "hello"]]'
fact d_b_rc $?
fact d_b_start_s "$(elapsed "$t")"
for i in a b; do
    fact "d_${i}_after" "$(systemctl is-active "stoftsmc@$i.service")"
    fact "d_${i}_triggered_by" "$(show "stoftsmc@$i.service" TriggeredBy)"
done
# One client, both arms at once: every request sent before any reply is read.
port "$OUT/port-both.jsonl" '[["/run/stoftsmc/a.sock", "state"], ["/run/stoftsmc/b.sock", "state"]]'
fact d_both_rc $?
q='[0.0, -1.2, 1.4, -1.6, -1.57, 0.0]'
runuser -u viewer -- "$VENV/bin/python" "$REPO/tests/systemd/port_client.py" "$OUT/port-viewer.jsonl" \
    "[[\"/run/stoftsmc/a.sock\", \"state\"], [\"/run/stoftsmc/a.sock\", \"move_to\", {\"q\": $q}],
      [\"/run/stoftsmc/a.sock\", \"shutdown\"]]"
fact d_viewer_rc $?
runuser -u op -- "$VENV/bin/python" "$REPO/tests/systemd/port_client.py" "$OUT/port-op.jsonl" \
    '[["/run/stoftsmc/a.sock", "hold"]]'
fact d_op_rc $?
watch_stop stoftsmc@b.service >"$OUT/b-stop.txt" 2>&1 &
watcher=$!
port "$OUT/port-root.jsonl" '[["/run/stoftsmc/a.sock", "state"], ["/run/stoftsmc/b.sock", "state"],
    ["/run/stoftsmc/b.sock", "shutdown"]]'
fact d_root_rc $?
wait_until 120 inactive stoftsmc@b.service
wait "$watcher"
# What was left in b's cgroup once its main process had exited (systemd waits for it, up to TimeoutStopSec)
fact d_b_after_main "$(grep ' main=0 ' "$OUT/b-stop.txt" | cut -d' ' -f3- | tr ';' '\n' | sed 's/^ *//' | grep -v '^$' | sort -u | paste -sd'|')"
fact d_b_result "$(show stoftsmc@b.service Result)"
fact d_b_exit_status "$(show stoftsmc@b.service ExecMainStatus)"
fact d_a_still "$(systemctl is-active stoftsmc@a.service)"
# The sockets first: a connection after a service's stop would start it again.
systemctl stop stoftsmc@a.socket stoftsmc@b.socket
systemctl stop stoftsmc@a.service
fact d_a_result "$(show stoftsmc@a.service Result)"
fact d_a_exit_status "$(show stoftsmc@a.service ExecMainStatus)"
journalctl -u stoftsmc@a -u stoftsmc@b -o cat >"$OUT/journal-port.txt"
journalctl -u simdrive-a -u simdrive-b -o cat >"$OUT/journal-simdrive-port.txt"
journalctl -b -o short-monotonic >"$OUT/journal-all.txt"
systemctl stop sniffer simdrive-a simdrive-b
fact total_s "$(cut -d' ' -f1 /proc/uptime)"
step "done"
