#!/usr/bin/env bash
# Benchmark (not a test): the loop's wake latency and compute p99 (sead's status histograms) with and
# without the live view. Each run is a fresh sead on a temp copy of config/sim.toml for SECONDS; "bridge"
# runs add sead-bridge at decimation 1 (full rate) with a WebSocket client subscribed to the telemetry,
# status and events. Runs alternate (alone, bridge, alone, ...) ROUNDS times; medians per case.
#
#   scripts/bridge-bench.sh [--seconds 20] [--rounds 3] [--json]
#
# Runs release binaries from this tree (cargo build --release --bin sead -p sead && cargo build --release
# -p sead-bridge); needs Python `websockets` (scripts/bridge-tests.sh installs it).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds=20 rounds=3 json=0
while [[ $# -gt 0 ]]; do
    case $1 in
        --seconds) seconds=$2; shift 2 ;;
        --rounds) rounds=$2; shift 2 ;;
        --json) json=1; shift ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
sead_bin=$root/target/release/sead
bridge_bin=$root/target/release/sead-bridge
for b in "$sead_bin" "$bridge_bin"; do [[ -x $b ]] || { echo "no $b (build --release first)" >&2; exit 1; }; done

dir=$(mktemp -d "${TMPDIR:-/tmp}/sead-bridge-bench.XXXXXX")
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    rm -rf "$dir"
}
trap cleanup EXIT
sock=$dir/sead.sock
sed -e "s#^path = \"/tmp/sead.sock\"#path = \"$sock\"#" -e "s|^status_line = .*|status_line = false|" \
    "$root/config/sim.toml" >"$dir/sim.toml"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
printf '[socket]\npath = "%s"\n[foxglove]\nlisten = "127.0.0.1:%s"\ndecimation = 1\n' "$sock" "$port" >"$dir/bridge.toml"

status() {
    python3 - "$sock" <<'EOF'
import json, socket, sys
s = socket.socket(socket.AF_UNIX); s.settimeout(2); s.connect(sys.argv[1])
s.sendall(b'{"cmd":"status"}\n'); f = s.makefile("rb"); st = json.loads(f.readline())["status"]
print(json.dumps({"wake_p99_us": st["wake_latency_us"]["p99"], "compute_p99_us": st["compute_us"]["p99"],
                  "cycles": st["cycles"], "missed_periods": st["missed_periods"],
                  "telemetry_dropped": st["telemetry_dropped"]}))
EOF
}

# A Foxglove client draining the bridge: subscribes to every channel, counts telemetry messages.
client() {
    python3 - "$port" "$seconds" <<'EOF'
import json, sys, time
from websockets.sync.client import connect
port, seconds = sys.argv[1], float(sys.argv[2])
with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
    chans, n, end, subscribed = {}, 0, time.monotonic() + seconds, False
    while time.monotonic() < end:
        try:
            m = ws.recv(timeout=0.5)
        except TimeoutError:
            continue
        if isinstance(m, bytes):
            n += m[0] == 1
            continue
        m = json.loads(m)
        if m.get("op") == "advertise":
            chans.update({c["id"]: c["topic"] for c in m["channels"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": c} for i, c in enumerate(chans)]}))
    print(n)
EOF
}

run() { # case
    : >"$dir/sead.log"
    "$sead_bin" --config "$dir/sim.toml" >>"$dir/sead.log" 2>&1 &
    local sead=$! bridge="" got=""
    pids+=("$sead")
    for _ in $(seq 100); do [[ -S $sock ]] && status >/dev/null 2>&1 && break; sleep 0.1; done
    if [[ $1 == bridge ]]; then
        "$bridge_bin" --config "$dir/bridge.toml" >"$dir/bridge.log" 2>&1 &
        bridge=$!
        pids+=("$bridge")
        for _ in $(seq 100); do python3 -c "import socket; socket.create_connection(('127.0.0.1', $port), 1)" 2>/dev/null && break; sleep 0.1; done
        got=$(client)
    else
        sleep "$seconds"
    fi
    local st
    st=$(status)
    [[ -n $bridge ]] && { kill "$bridge"; wait "$bridge" 2>/dev/null || true; }
    kill "$sead"; wait "$sead" 2>/dev/null || true
    rm -f "$sock"
    python3 -c "import json,sys; d=json.loads(sys.argv[1]); d['case']=sys.argv[2]; d['ws_messages']=int(sys.argv[3] or 0); print(json.dumps(d))" "$st" "$1" "${got:-0}"
}

results=()
for r in $(seq "$rounds"); do
    for c in alone bridge; do
        line=$(run "$c")
        results+=("$line")
        [[ $json == 1 ]] || echo "round $r: $line"
    done
done
printf '%s\n' "${results[@]}" | python3 -c '
import json, statistics, sys
rows = [json.loads(l) for l in sys.stdin]
out = {}
for case in ("alone", "bridge"):
    rs = [r for r in rows if r["case"] == case]
    out[case] = {k: statistics.median(r[k] for r in rs) for k in ("wake_p99_us", "compute_p99_us")}
    out[case]["wake_p99_runs"] = [r["wake_p99_us"] for r in rs]
    out[case]["compute_p99_runs"] = [r["compute_p99_us"] for r in rs]
    out[case]["telemetry_dropped"] = sum(r["telemetry_dropped"] for r in rs)
out["bridge"]["ws_messages_per_s"] = [round(r["ws_messages"] / float(sys.argv[1])) for r in rows if r["case"] == "bridge"]
print(json.dumps(out, indent=1))
' "$seconds"
