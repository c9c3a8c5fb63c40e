#!/usr/bin/env bash
# Benchmark (not a test): the loop's wake latency and compute p99 (sead's status histograms) with and
# without the live view, and whether anything drops at 1 kHz for every axis. Each run is a fresh sead on a
# temp copy of CONFIG (default config/sim.toml; config/exo-sim.toml for six axes) for SECONDS; "bridge" runs
# add sead-bridge at decimation 1 (full rate) with a WebSocket client subscribed to every channel (it counts
# telemetry messages and cycle gaps per axis channel); "record" runs are "bridge" plus an MCAP recording of
# the whole run (its `sead.recording` counts read back with the `mcap` Python package). Runs alternate
# (alone, bridge, record, alone, ...) ROUNDS times; medians per case.
#
#   scripts/bridge-bench.sh [--config config/exo-sim.toml] [--zenoh] [--seconds 20] [--rounds 3] [--json]
#
# --zenoh: the bridge also runs its zenoh face on loopback at decimation 1 (build it with --features zenoh),
# and a Python zenoh peer (eclipse-zenoh, scripts/zenoh-tests.sh installs it) subscribes to every key of it,
# so the bridge publishes every sample over zenoh too; `zenoh_samples_per_s` counts them.
#
# Runs release binaries from this tree (cargo build --release --bin sead --bin seactl -p sead && cargo build
# --release -p sead-bridge); needs Python `websockets` and `mcap` (scripts/bridge-tests.sh and
# scripts/mcap-tests.sh install them).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# shellcheck source=scripts/lib/sead.sh
source "$root/scripts/lib/sead.sh"
seconds=20 rounds=3 json=0 zenoh=0 config=$root/config/sim.toml
while [[ $# -gt 0 ]]; do
    case $1 in
        --config) config=$(realpath "$2"); shift 2 ;;
        --zenoh) zenoh=1; shift ;;
        --seconds) seconds=$2; shift 2 ;;
        --rounds) rounds=$2; shift 2 ;;
        --json) json=1; shift ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
sead_bin=$root/target/release/sead
bridge_bin=$root/target/release/sead-bridge
for b in "$sead_bin" "$bridge_bin"; do [[ -x $b ]] || { echo "no $b (build --release first)" >&2; exit 1; }; done

sead_workdir sead-bridge-bench
sock=$dir/sead.sock
sead_config "$config" "$dir/sim.toml" "$sock"
port=$(free_port)
printf '[socket]\npath = "%s"\n[foxglove]\nlisten = "127.0.0.1:%s"\ndecimation = 1\n' "$sock" "$port" >"$dir/bridge.toml"
zport=$(free_port)
if [[ $zenoh == 1 ]]; then
    printf '[zenoh]\nmode = "peer"\nlisten = ["tcp/127.0.0.1:%s"]\ninstance = "bench"\ndecimation = 1\n' "$zport" >>"$dir/bridge.toml"
fi

# A zenoh peer subscribed to every key the bridge publishes; prints the telemetry samples it got.
zenoh_peer() {
    python3 - "$zport" "$seconds" <<'EOF'
import sys, time, zenoh
port, seconds = sys.argv[1], float(sys.argv[2])
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
n = [0]
def on(sample):
    if str(sample.key_expr).endswith("/telemetry"):
        n[0] += 1
with zenoh.open(conf) as session:
    sub = session.declare_subscriber("sead/bench/**", on)
    time.sleep(seconds)
print(n[0])
EOF
}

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

# A Foxglove client draining the bridge: subscribes to every channel; per telemetry channel the messages
# received and the cycles missing between the first and the last (JSON {"topic": [messages, gaps]}).
client() {
    python3 - "$port" "$seconds" <<'EOF'
import json, struct, sys, time
from websockets.sync.client import connect
port, seconds = sys.argv[1], float(sys.argv[2])
with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
    chans, subs, end = {}, {}, time.monotonic() + seconds
    per, last = {}, {}
    while time.monotonic() < end:
        try:
            m = ws.recv(timeout=0.5)
        except TimeoutError:
            continue
        if isinstance(m, bytes):
            if m[0] != 1:
                continue
            topic = subs.get(struct.unpack_from("<I", m, 1)[0])
            if not topic or not topic.endswith("/telemetry"):
                continue
            cycle = json.loads(m[13:])["cycle"]
            n, gaps = per.get(topic, (0, 0))
            if topic in last and cycle > last[topic] + 1:
                gaps += cycle - last[topic] - 1
            last[topic] = cycle
            per[topic] = (n + 1, gaps)
            continue
        m = json.loads(m)
        if m.get("op") == "advertise":
            new = [c for c in m["channels"] if c["id"] not in chans]
            chans.update({c["id"]: c["topic"] for c in new})
            start = len(subs)
            subs.update({start + i: c["topic"] for i, c in enumerate(new)})
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": start + i, "channelId": c["id"]} for i, c in enumerate(new)]}))
    print(json.dumps(per))
EOF
}

# The `sead.recording` counts of a finished MCAP recording.
recording_counts() {
    python3 - "$1" <<'EOF'
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
r = meta.get("sead.recording", {})
n, first, last = (int(r.get(k, -1)) for k in ("telemetry_messages", "first_cycle", "last_cycle"))
axes = len({c.topic for c in make_reader(open(sys.argv[1], "rb")).get_summary().channels.values()
            if c.topic.endswith("/telemetry")})
print(json.dumps({"recorded": n, "record_dropped": int(r.get("dropped_samples", -1)),
                  "record_missing": (last - first + 1) * axes - n,
                  "frames": int(r.get("frames", 0)), "frames_dropped": int(r.get("dropped_frames", 0))}))
EOF
}

ctl() { "$root/target/release/seactl" --socket "$sock" "$@"; }

run() { # case
    : >"$dir/sead.log"
    rm -f "$dir/run.mcap"
    sead_start "$sead_bin" "$dir/sim.toml" "$dir/sead.log" "$sock" 10 >&2
    local sead=$sead_pid bridge="" got="{}" rec='{}' zpeer="" zn=0
    local t0
    t0=$(date +%s.%N)
    [[ $1 == record ]] && ctl record "$dir/run.mcap" >/dev/null
    if [[ $1 != alone ]]; then
        "$bridge_bin" --config "$dir/bridge.toml" >"$dir/bridge.log" 2>&1 &
        bridge=$!
        pids+=("$bridge")
        wait_for "sead-bridge on $port" 10 port_open "$port" >&2 || true
        [[ $zenoh == 1 ]] && { zenoh_peer >"$dir/zenoh.out" 2>"$dir/zenoh.err" & zpeer=$!; }
        got=$(client)
        [[ $zenoh == 1 ]] && { wait "$zpeer" || true; zn=$(cat "$dir/zenoh.out"); }
    else
        sleep "$seconds"
    fi
    local st
    st=$(status)
    if [[ $1 == record ]]; then
        local ticks t1
        ticks=$(recorder_ticks "$sead") t1=$(date +%s.%N)
        ctl record stop >/dev/null
        rec=$(recording_counts "$dir/run.mcap" |
            python3 -c 'import json, sys; d = json.load(sys.stdin); d["recorder_cpu_pct"] = round(100 * float(sys.argv[1]) / float(sys.argv[2]) / (float(sys.argv[3]) - float(sys.argv[4])), 1); print(json.dumps(d))' \
                "$ticks" "$(getconf CLK_TCK)" "$t1" "$t0")
    fi
    [[ -n $bridge ]] && { kill "$bridge"; wait "$bridge" 2>/dev/null || true; }
    kill "$sead"; wait "$sead" 2>/dev/null || true
    rm -f "$sock"
    python3 -c "
import json, sys
d = json.loads(sys.argv[1]); d['case'] = sys.argv[2]; d['ws'] = json.loads(sys.argv[3]); d.update(json.loads(sys.argv[4]))
d['zenoh_samples'] = int(sys.argv[5] or 0)
print(json.dumps(d))" "$st" "$1" "$got" "$rec" "${zn:-0}"
}

results=()
for r in $(seq "$rounds"); do
    for c in alone bridge record; do
        line=$(run "$c")
        results+=("$line")
        [[ $json == 1 ]] || echo "round $r: $line"
    done
done
printf '%s\n' "${results[@]}" | python3 -c '
import json, statistics, sys
seconds = float(sys.argv[1])
rows = [json.loads(l) for l in sys.stdin]
out = {}
for case in ("alone", "bridge", "record"):
    rs = [r for r in rows if r["case"] == case]
    o = out[case] = {k: statistics.median(r[k] for r in rs) for k in ("wake_p99_us", "compute_p99_us")}
    o["wake_p99_runs"] = [r["wake_p99_us"] for r in rs]
    o["compute_p99_runs"] = [r["compute_p99_us"] for r in rs]
    o["telemetry_dropped"] = sum(r["telemetry_dropped"] for r in rs)
    o["missed_periods"] = sum(r["missed_periods"] for r in rs)
    if case != "alone":
        o["ws_axes"] = [len(r["ws"]) for r in rs]
        o["ws_messages_per_s_per_axis"] = [sorted(round(n / seconds) for n, _ in r["ws"].values()) for r in rs]
        o["ws_cycle_gaps"] = sum(g for r in rs for _, g in r["ws"].values())
        o["zenoh_samples_per_s"] = [round(r["zenoh_samples"] / seconds) for r in rs]
    if case == "record":
        o["recorded_messages"] = [r["recorded"] for r in rs]
        o["record_dropped"] = sum(r["record_dropped"] for r in rs)
        o["record_missing"] = sum(r["record_missing"] for r in rs)
        o["recorded_frames"] = [r["frames"] for r in rs]
        o["frames_dropped"] = sum(r["frames_dropped"] for r in rs)
        o["recorder_cpu_pct"] = [r["recorder_cpu_pct"] for r in rs]
print(json.dumps(out, indent=1))
' "$seconds"
