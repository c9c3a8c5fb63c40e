#!/usr/bin/env bash
# The live view end to end: `sead` on the embedded simulator (a temp copy of config/sim.toml with its own
# socket), two `sead-bridge`s on it — one with allow_set at full rate (decimation 1), one read-only at
# decimation 10 — and a Foxglove WebSocket client that is not the foxglove crate (bridge/tests/live_view.py,
# Python `websockets`, installed here when missing): telemetry ≥ 90 % of 1000/decimation messages in every
# second for 5 s, raw frames only while a client is subscribed to /sead/can0/frames (the bridge's own
# frames connection to sead comes and goes with the subscription: sead's `clients`), parameters shown
# from sead's status (mode and gains) and set through the socket, an out-of-range gain refused with
# sead's error, nothing settable without allow_set (checked while the other bridge is stopped by
# SIGSTOP: the loop's telemetry queue drops nothing); then sead restarts and the read-only bridge,
# reconnecting by itself, streams again; and Foxglove's own client library (@foxglove/ws-protocol on
# Node, bridge/tests/ws_protocol_client.mjs) reads the read-only bridge. Called by scripts/test.sh.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}

log() { printf '[bridge-tests] %s\n' "$*"; }
# shellcheck source=scripts/lib/sead.sh
source "$root/scripts/lib/sead.sh"

log "unit tests of sead-bridge"
cargo test -p sead-bridge

if ! python3 -c 'import websockets.sync.client' 2>/dev/null; then
    log "installing websockets (Python) for the WebSocket client"
    python3 -m pip install --quiet 'websockets>=13' 2>/dev/null ||
        python3 -m pip install --quiet --break-system-packages 'websockets>=13' ||
        { log "cannot install websockets: the live-view test cannot run"; exit 1; }
fi

cargo build --bin sead -p sead
cargo build --bin sead-bridge -p sead-bridge
target=$(target_dir)
sead_bin=$target/debug/sead
bridge_bin=$target/debug/sead-bridge

sead_workdir sead-bridge-tests 30

sock=$dir/sead.sock
sead_config config/sim.toml "$dir/sim.toml" "$sock"

start_sead() { sead_start "$sead_bin" "$dir/sim.toml" "$dir/sead.log" "$sock"; }

start_sead
port_set=$(free_port)
port_ro=$(free_port)
while [[ $port_ro == "$port_set" ]]; do port_ro=$(free_port); done
cat >"$dir/bridge-set.toml" <<EOF
[socket]
path = "$sock"
[foxglove]
listen = "127.0.0.1:$port_set"
decimation = 1
allow_set = true
EOF
cat >"$dir/bridge-ro.toml" <<EOF
[socket]
path = "$sock"
[foxglove]
listen = "127.0.0.1:$port_ro"
decimation = 10
EOF
"$bridge_bin" --config "$dir/bridge-set.toml" >"$dir/bridge-set.log" 2>&1 &
bridge_set_pid=$!
pids+=("$bridge_set_pid")
"$bridge_bin" --config "$dir/bridge-ro.toml" >"$dir/bridge-ro.log" 2>&1 &
pids+=($!)
wait_for "sead-bridge (allow_set) on $port_set" 20 port_open "$port_set"
wait_for "sead-bridge (read-only) on $port_ro" 20 port_open "$port_ro"

log "allow_set, decimation 1 (full rate), raw frames when asked"
python3 bridge/tests/live_view.py --url "ws://127.0.0.1:$port_set" --socket "$sock" --decimation 1 --allow-set --frames
log "read-only, decimation 10, while the full-rate bridge is stopped (SIGSTOP): sead drops that one's samples only"
dropped_before=$(sead_field "$sock" telemetry_dropped)
kill -STOP "$bridge_set_pid"
python3 bridge/tests/live_view.py --url "ws://127.0.0.1:$port_ro" --socket "$sock" --decimation 10 --read-only
dropped_after=$(sead_field "$sock" telemetry_dropped)
kill -CONT "$bridge_set_pid"
if [[ $dropped_after != "$dropped_before" ]]; then
    log "the loop's telemetry queue dropped $((dropped_after - dropped_before)) samples while a bridge was stopped"
    exit 1
fi
echo "test result: ok. 1 passed; 0 failed; (bridge-tests.sh: a stopped bridge costs the loop no telemetry: dropped $dropped_before → $dropped_after)"
# sead gave up on the stopped bridge's subscription (1 s without a line taken); running again, it resubscribes.
subscribed_again() { [[ $(grep -c "subscribed to" "$dir/bridge-set.log") -ge 2 ]]; }
wait_for "the resumed bridge's new subscription" 15 subscribed_again
echo "test result: ok. 1 passed; 0 failed; (bridge-tests.sh: the stopped bridge resubscribed once resumed)"

log "sead restarts: the bridge reconnects by itself"
sead_stop || { log "sead did not stop cleanly"; exit 1; }
start_sead
python3 bridge/tests/live_view.py --url "ws://127.0.0.1:$port_ro" --socket "$sock" --decimation 10 --read-only
subscribed=$(grep -c "subscribed to" "$dir/bridge-ro.log" || true)
if [[ $subscribed -lt 2 ]]; then
    log "the read-only bridge subscribed $subscribed time(s); expected a second subscription after the restart"
    exit 1
fi
log "the read-only bridge subscribed $subscribed times (reconnected after the restart)"
echo "test result: ok. 1 passed; 0 failed; (bridge-tests.sh: reconnect after a sead restart)"

# Foxglove's own client library, as Foxglove's tooling and Lichtblick build on it: @foxglove/ws-protocol's
# FoxgloveClient on Node's `ws` (from the npm registry, installed into the temp dir; Node from Debian's
# packages when missing).
if ! command -v npm >/dev/null; then
    log "installing Node.js and npm (Debian packages) for Foxglove's client library"
    apt-get update -qq && apt-get install -y -qq nodejs npm >/dev/null ||
        { log "cannot install Node.js: the ws-protocol client check cannot run"; exit 1; }
fi
log "@foxglove/ws-protocol's FoxgloveClient on the read-only bridge"
mkdir -p "$dir/ws-protocol"
npm install --silent --no-audit --no-fund --prefix "$dir/ws-protocol" @foxglove/ws-protocol@0.8.0 ws@8 >/dev/null ||
    { log "cannot install @foxglove/ws-protocol from npm"; exit 1; }
# An ES module resolves its imports from where it lies: run a copy beside the packages.
cp bridge/tests/ws_protocol_client.mjs "$dir/ws-protocol/"
node "$dir/ws-protocol/ws_protocol_client.mjs" "ws://127.0.0.1:$port_ro" 10 3
echo "test result: ok. 1 passed; 0 failed; (bridge-tests.sh: Foxglove's ws-protocol client)"
