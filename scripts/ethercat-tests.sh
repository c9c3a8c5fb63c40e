#!/usr/bin/env bash
# Builds and runs the EtherCAT tests that need a network interface: a network namespace with a veth pair
# ecA <-> ecB, `sea-sim ethercat` on ecB, a second pair ecC <-> ecD with a six-SubDevice segment
# (`sea-sim ethercat --axes 6`) on ecD, and on ecA / ecC, over AF_PACKET: ethercrab's MainDevice (`--features
# ethercat-tests --test esc_veth`), sead's `EthercatActuators` under a process-wide counting allocator
# (`--test ecat_alloc`, one drive and six), the sead binary with config/ethercat.toml and
# config/exo-ethercat.toml (`--test ecat_daemon`); then SOEM
# (tests/esc_soem.py, pysoem installed when missing). Needs root (namespaces, CAP_NET_RAW). The namespace
# and the simulator are removed on every exit path, failures and signals included.
# Arguments go to every test binary (e.g. a test name filter).
#
# Environment: RUST_* and SEAD_* variables reach the tests.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
log() { echo "ethercat-tests: $*" >&2; }

[[ $(id -u) -eq 0 ]] || { log "needs root (network namespace, AF_PACKET)"; exit 1; }

# cargo prints one JSON message per artifact; pick the executables of the named target.
artifact() {
    python3 -c '
import json, sys
want = sys.argv[1]
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == want and m.get("executable"):
        print(m["executable"])
' "$1"
}

log "building sea-sim, sead, seactl and the esc_veth / ecat_daemon test binaries"
sim_bin=$(cargo build --bin sea-sim --message-format=json-render-diagnostics | artifact sea-sim)
test_bin=$(cargo test --features vcan-tests,ethercat-tests --test esc_veth --no-run --message-format=json-render-diagnostics |
    artifact esc_veth)
daemon_bin=$(cargo test --features vcan-tests,ethercat-tests --test ecat_daemon --no-run --message-format=json-render-diagnostics |
    artifact ecat_daemon)
alloc_bin=$(cargo test --features vcan-tests,ethercat-tests --test ecat_alloc --no-run --message-format=json-render-diagnostics |
    artifact ecat_alloc)
[[ -x $sim_bin && -x $test_bin && -x $daemon_bin && -x $alloc_bin ]] ||
    { log "cargo built no sea-sim, esc_veth, ecat_daemon or ecat_alloc binary"; exit 1; }
export CARGO_MANIFEST_DIR=$root CARGO_PKG_NAME=sead

ns=sead-ecat-$$
sim_pid=
sim6_pid=
cleanup() {
    local rc=$?
    for pid in $sim_pid $sim6_pid; do
        if kill -0 "$pid" 2>/dev/null; then
            kill -TERM "$pid" 2>/dev/null || true
            wait "$pid" 2>/dev/null || true
        fi
    done
    # Anything else still inside the namespace was started here too.
    local pids
    pids=$(ip netns pids "$ns" 2>/dev/null || true)
    [[ -z $pids ]] || kill -KILL $pids 2>/dev/null || true
    ip netns del "$ns" 2>/dev/null || true
    [[ -z ${sim_log:-} ]] || rm -f "$sim_log"
    [[ -z ${sim6_log:-} ]] || rm -f "$sim6_log"
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

log "namespace $ns: veth ecA <-> ecB, ecC <-> ecD, ecE <-> ecF"
ip netns add "$ns"
in_ns() { ip netns exec "$ns" "$@"; }
in_ns ip link set lo up
in_ns ip link add ecA type veth peer name ecB
in_ns ip link add ecC type veth peer name ecD
# A spare pair: ecat_daemon starts a simulator of its own on ecF (a drive fault at a time it knows).
in_ns ip link add ecE type veth peer name ecF
for dev in ecA ecB ecC ecD ecE ecF; do
    # No IPv6 autoconfiguration chatter on the segment.
    in_ns sysctl -qw "net.ipv6.conf.$dev.disable_ipv6=1" 2>/dev/null || true
    in_ns ip link set "$dev" up
done

# `ip netns exec` (and chrt) exec the program, so $! is the simulator itself. It runs SCHED_FIFO where
# the host allows it: on a shared non-real-time VM a normal-priority simulator answers late now and then.
rt=()
if chrt -f 1 true 2>/dev/null; then rt=(chrt -f 70); fi
# Its log (watchdog expiries with their time) is read by ecat_daemon (SEAD_ESC_LOG) and shown here too;
# ecat_daemon makes it drop out of OP with SIGUSR1 (SEAD_ESC_PID). --inputs-after-outputs: the embedded
# simulator's timing model (a sample shows the period its SYNC starts), so that ecat_daemon's RMSE
# compares the transports, not the models (a real drive's timing costs one period: docs/performance.md).
sim_log=$(mktemp /tmp/sea-sim-ethercat.XXXXXX.log)
ip netns exec "$ns" "${rt[@]}" "$sim_bin" ethercat --iface ecB --inputs-after-outputs 2> >(tee "$sim_log" >&2) &
sim_pid=$!
# Six SubDevices on one segment (each its own drive, board and plant); SIGUSR1 takes the third out of OP
# (ecat_alloc's and ecat_daemon's fault on one axis: SEAD_ESC6_PID).
sim6_log=$(mktemp /tmp/sea-sim-ethercat6.XXXXXX.log)
ip netns exec "$ns" "${rt[@]}" "$sim_bin" ethercat --iface ecD --axes 6 --usr1-axis 3 --inputs-after-outputs \
    2> >(tee "$sim6_log" >&2) &
sim6_pid=$!
sleep 0.3
kill -0 "$sim_pid" 2>/dev/null || { log "sea-sim ethercat did not start"; exit 1; }
kill -0 "$sim6_pid" 2>/dev/null || { log "sea-sim ethercat --axes 6 did not start"; exit 1; }
six=(SEAD_ETHERCAT6_IFACE=ecC SEAD_ESC6_PID="$sim6_pid" SEAD_ESC6_LOG="$sim6_log"
    SEAD_ETHERCAT_SPARE_IFACE=ecE SEAD_ETHERCAT_SPARE_PEER=ecF)

test_args=(--test-threads=1)
if [[ " $* " != *" --color"* ]]; then
    if [[ -t 1 ]]; then test_args+=(--color=always); else test_args+=(--color=never); fi
fi
test_args+=("$@")

log "running the tests on ecA"
in_ns env SEAD_ETHERCAT_IFACE=ecA "$test_bin" "${test_args[@]}"
log "EthercatActuators on ecA: allocations in the cyclic phase, round trip"
in_ns env SEAD_ETHERCAT_IFACE=ecA SEAD_ESC_PID="$sim_pid" "${six[@]}" "$alloc_bin" "${test_args[@]}"
log "the sead binary over EtherCAT on ecA (one drive) and ecC (six)"
in_ns env SEAD_ETHERCAT_IFACE=ecA SEAD_ESC_PID="$sim_pid" SEAD_ESC_LOG="$sim_log" "${six[@]}" \
    "$daemon_bin" "${test_args[@]}"

# SOEM, the other common MainDevice, through pysoem (a wheel from PyPI; installed here when missing).
if ! python3 -c 'import pysoem' 2>/dev/null; then
    log "installing pysoem (SOEM's Python binding)"
    python3 -m pip install --quiet pysoem 2>/dev/null ||
        python3 -m pip install --quiet --break-system-packages pysoem ||
        { log "cannot install pysoem: the SOEM check cannot run"; exit 1; }
fi
log "SOEM (pysoem) on ecA"
in_ns env SEAD_ETHERCAT_IFACE=ecA python3 "$root/tests/esc_soem.py"
