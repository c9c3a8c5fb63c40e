#!/usr/bin/env python3
"""sead-bridge seen by a Foxglove WebSocket client that is not the foxglove crate: Python `websockets`
speaking the Foxglove WebSocket protocol v1 (serverInfo, advertise → subscribe → binary messageData,
getParameters / setParameters, status; with --frames the raw frames, which flow only while subscribed).
The client offers both names of that protocol,
`foxglove.websocket.v1` (ws-protocol's) and `foxglove.sdk.v1` (the same messages under the name the foxglove
crate ≥ 0.x negotiates); the server picks the latter. sead's own state is read straight from its socket.

    live_view.py --url ws://127.0.0.1:PORT --socket /path/sead.sock --decimation N [--allow-set | --read-only] [--frames]

Run by scripts/bridge-tests.sh against a running sead (embedded simulator) and sead-bridge. Prints one
line per check and a closing `test result:` line; exits 1 when a check fails.
"""

import argparse
import json
import socket
import struct
import sys
import time

from websockets.sync.client import connect

OFFERED = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
SUBPROTOCOL = "foxglove.sdk.v1"
PERIOD_S = 0.001  # sead's loop period in config/sim.toml

passed = 0
failed = 0


def check(name, ok, detail=""):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {name} {detail}")
    else:
        failed += 1
        print(f"FAIL {name} {detail}")


def sead_status(path):
    """sead's status from its control socket (the bridge is not involved)."""
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(2)
    s.connect(path)
    s.sendall(b'{"cmd":"status"}\n')
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = s.recv(65536)
        if not chunk:
            break
        buf += chunk
    s.close()
    return json.loads(buf)["status"]


class Client:
    def __init__(self, ws):
        self.ws = ws
        self.channels = {}
        self.server_info = None
        self.statuses = []  # server "status" ops: errors shown to this client
        self.replies = {}  # parameterValues by request id
        self.messages = {}  # subscription id -> [(recv time, payload)]
        self.subs = {}
        self.next_sub = 1

    def pump(self, seconds):
        """Read everything the server sends for `seconds`."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            try:
                msg = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(msg, bytes):
                op = msg[0]
                if op == 0x01:  # messageData: op, u32 subscription id, u64 log time, payload
                    sub, _log_time = struct.unpack_from("<IQ", msg, 1)
                    self.messages.setdefault(sub, []).append((time.monotonic(), msg[13:]))
                continue
            m = json.loads(msg)
            op = m.get("op")
            if op == "serverInfo":
                self.server_info = m
            elif op == "advertise":
                for c in m["channels"]:
                    self.channels[c["topic"]] = c
            elif op == "status":
                self.statuses.append(m)
            elif op == "parameterValues":
                self.replies[m.get("id")] = m["parameters"]

    def wait(self, cond, seconds=5):
        end = time.monotonic() + seconds
        while not cond() and time.monotonic() < end:
            self.pump(0.05)
        return cond()

    def subscribe(self, topic):
        sub = self.next_sub
        self.next_sub += 1
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sub, "channelId": self.channels[topic]["id"]}]}))
        self.subs[topic] = sub
        return sub

    def unsubscribe(self, topic):
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [self.subs.pop(topic)]}))

    def set_parameters(self, req_id, params):
        self.ws.send(json.dumps({"op": "setParameters", "id": req_id, "parameters": params}))
        self.wait(lambda: req_id in self.replies)
        return {p["name"]: p.get("value") for p in self.replies.get(req_id, [])}

    def get_parameters(self, req_id):
        self.ws.send(json.dumps({"op": "getParameters", "id": req_id, "parameterNames": []}))
        self.wait(lambda: req_id in self.replies)
        return {p["name"]: p.get("value") for p in self.replies.get(req_id, [])}

    def errors_since(self, n):
        return [s["message"] for s in self.statuses[n:] if s.get("level") == 2]


def telemetry_rate(c, decimation, seconds=5.0):
    """≥ 90 % of 1000 / decimation messages per second over `seconds` (the issue's figure), every second
    printed; a second of a VM stall may hold fewer, and the loop's own missed periods are in `lost`."""
    topic = "/sead/axis0/telemetry"
    sub = c.subscribe(topic)
    c.wait(lambda: len(c.messages.get(sub, [])) > 0, 5)
    c.messages[sub] = []
    start = time.monotonic()
    c.pump(seconds)
    got = c.messages.get(sub, [])
    expected = 1.0 / (PERIOD_S * decimation)
    buckets = [0] * int(seconds)
    for t, _ in got:
        k = int(t - start)
        if 0 <= k < len(buckets):
            buckets[k] += 1
    samples = [json.loads(p) for _, p in got]
    steps = [b["t_s"] - a["t_s"] for a, b in zip(samples, samples[1:])]
    nominal = PERIOD_S * decimation
    lost = sum(max(0, round(s / nominal) - 1) for s in steps)
    fields = set(samples[0]) if samples else set()
    schema = set(json.loads(c.channels[topic]["schema"])["properties"])
    check("telemetry channel is JSON, its schema names exactly the fields sead sends (axis optional)",
          c.channels[topic]["encoding"] == "json" and c.channels[topic]["schemaName"] == "sead.Telemetry"
          and schema - {"axis"} == fields - {"axis"}
          and {"t_s", "ref_n", "force_n", "cmd_nm", "d_hat", "alpha_hat", "force_rate_hat", "state",
               "mode", "wake_latency_us", "compute_us"} <= fields,
          f"fields {sorted(fields)}, schema {sorted(schema)}")
    check(f"telemetry at decimation {decimation}: ≥ 90 % of {expected:.0f} per second over {seconds:.0f} s",
          len(got) >= 0.9 * expected * seconds and min(buckets) > 0,
          f"per second {buckets}, {len(got)} in {seconds:.0f} s, {lost} missing by t_s (the loop's missed periods included)")
    return len(got), lost


def poll(cond, seconds):
    """`cond()` true within `seconds` (polled; a bound for a stalled machine, not a timing claim)."""
    end = time.monotonic() + seconds
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


CAN0_FRAMES = "/sead/can0/frames"
PROCESS_DATA = "/sead/ethercat/process_data"
SYNC_ID = 0x80
SENSOR_ID = 0x120


def frames_when_asked(c, path, seconds=1.0):
    """Raw frames only while subscribed: the bridge opens its own `subscribe-frames` connection to sead
    on the subscription (sead's `clients` goes up by one) and closes it on the unsubscription."""
    check("frame channels advertised before any frame: /sead/can0/frames (sead.CanFrame), "
          "/sead/ethercat/process_data (sead.ProcessData), JSON",
          CAN0_FRAMES in c.channels and PROCESS_DATA in c.channels
          and c.channels[CAN0_FRAMES]["schemaName"] == "sead.CanFrame"
          and c.channels[PROCESS_DATA]["schemaName"] == "sead.ProcessData"
          and {c.channels[t]["encoding"] for t in (CAN0_FRAMES, PROCESS_DATA)} == {"json"},
          f"{sorted(t for t in c.channels if 'frames' in t or 'process' in t)}")
    before = sead_status(path)["clients"]
    sub = c.subscribe(CAN0_FRAMES)
    first = c.wait(lambda: len(c.messages.get(sub, [])) > 0, 10)
    opened = poll(lambda: sead_status(path)["clients"] == before + 1, 10)
    check("a subscription to /sead/can0/frames: frames arrive, and the bridge holds one more connection to sead",
          first and opened, f"clients {before} → {sead_status(path)['clients']}")
    c.messages[sub] = []
    c.pump(seconds)
    msgs = [json.loads(p) for _, p in c.messages.get(sub, [])]
    cycles = {m["cycle"] for m in msgs}
    syncs = [m for m in msgs if m["id"] == SYNC_ID and m["dir"] == "tx"]
    sensor = [m for m in msgs if m["id"] == SENSOR_ID and m["dir"] == "rx"]
    schema = set(json.loads(c.channels[CAN0_FRAMES]["schema"])["properties"])
    fields = {frozenset(m) for m in msgs}
    check("frame messages are sead's CAN frame messages: the schema names exactly their fields, bus 0",
          msgs and fields == {frozenset(schema)} and all(m["bus"] == 0 for m in msgs),
          f"{len(msgs)} frames, schema {sorted(schema)}, fields {[sorted(f) for f in fields]}")
    per_cycle = len(msgs) / max(1, len(cycles))
    check(f"frames for {seconds:.0f} s: SYNCs (id {SYNC_ID}, tx) and the sensor board's 0x120 (rx), "
          "each with its cycle, ≥ 3 per cycle on average",
          syncs and sensor and all(isinstance(m["cycle"], int) for m in msgs) and per_cycle >= 3,
          f"{len(msgs)} frames in {len(cycles)} cycles ({per_cycle:.2f} per cycle), {len(syncs)} SYNCs, "
          f"{len(sensor)} sensor frames")
    c.unsubscribe(CAN0_FRAMES)
    closed = poll(lambda: sead_status(path)["clients"] == before, 10)
    c.pump(0.3)
    c.messages[sub] = []
    c.pump(0.5)
    check("unsubscribed: the bridge's frames connection to sead is gone and no frame arrives",
          closed and not c.messages.get(sub), f"clients back to {sead_status(path)['clients']} (before {before})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--socket", required=True)
    ap.add_argument("--decimation", type=int, required=True)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--allow-set", action="store_true")
    mode.add_argument("--read-only", action="store_true")
    ap.add_argument("--frames", action="store_true", help="also check the raw frames, when asked")
    args = ap.parse_args()

    with connect(args.url, subprotocols=OFFERED, max_size=None, open_timeout=5) as ws:
        return run(Client(ws), args)


def run(c, args):
    check(f"handshake: serverInfo and the {SUBPROTOCOL} subprotocol",
          c.wait(lambda: c.server_info is not None and "/sead/axis0/telemetry" in c.channels)
          and c.ws.subprotocol == SUBPROTOCOL,
          f"capabilities {c.server_info and c.server_info.get('capabilities')}")
    check("channels advertised: telemetry, status, bridge, events as foxglove.Log",
          {"/sead/axis0/telemetry", "/sead/status", "/sead/bridge", "/sead/events"} <= set(c.channels)
          and c.channels["/sead/events"]["schemaName"] == "foxglove.Log",
          f"{sorted(c.channels)}")
    status_sub = c.subscribe("/sead/status")
    events_sub = c.subscribe("/sead/events")

    telemetry_rate(c, args.decimation)
    if args.frames:
        frames_when_asked(c, args.socket)
    statuses = [json.loads(p) for _, p in c.messages.get(status_sub, [])]
    status_schema = set(json.loads(c.channels["/sead/status"]["schema"])["properties"])
    direct = set(sead_status(args.socket))
    check("status channel carries sead's status; its schema names only fields sead's status has",
          statuses and set(statuses[-1]) == direct and status_schema <= direct,
          f"{len(statuses)} status messages, schema beyond sead's: {sorted(status_schema - direct)}")

    direct = sead_status(args.socket)
    before = direct["mode"]
    params = c.get_parameters("get-1")
    check("parameters show the mode", params.get("mode") == before, f"{params}")
    running = {f"gains.{k}": v for k, v in (direct.get("gains") or {}).items()}
    check("parameters show the gains sead's status reports, before any set",
          running and all(params.get(k) == v for k, v in running.items()),
          f"status gains {running}, parameters {params}")

    if args.read_only:
        n = len(c.statuses)
        other = "zero-force" if before != "zero-force" else "tracking"
        reply = c.set_parameters("set-ro", [{"name": "mode", "value": other},
                                            {"name": "gains.wc", "value": 11.0, "type": "float64"}])
        errors = c.errors_since(n) if c.wait(lambda: c.errors_since(n), 2) else []
        time.sleep(0.3)
        now = sead_status(args.socket)
        after = now["mode"]
        check("without allow_set a set is refused and nothing changes (the reply: the values unchanged)",
              any("read-only" in e for e in errors) and after == before and reply.get("mode") == before
              and reply.get("gains.wc") == running.get("gains.wc") != 11.0
              and now.get("gains") == direct.get("gains"),
              f"errors {errors}, mode {before} → {after}, reply {reply}, gains {direct.get('gains')} → {now.get('gains')}")
    else:
        reply = c.set_parameters("set-mode", [{"name": "mode", "value": "zero-force"}])
        ok = c.wait(lambda: sead_status(args.socket)["mode"] == "zero-force", 3)
        check("allow_set: mode zero-force reaches the loop (sead's status shows it)",
              ok and reply.get("mode") == "zero-force", f"reply {reply}")
        check("the mode change arrives as a foxglove.Log event",
              c.wait(lambda: any(b"mode tracking \xe2\x86\x92 zero-force" in p
                                 for _, p in c.messages.get(events_sub, [])), 3),
              f"{len(c.messages.get(events_sub, []))} events")
        reply = c.set_parameters("set-back", [{"name": "mode", "value": before}])
        ok = c.wait(lambda: sead_status(args.socket)["mode"] == before, 3)
        check(f"allow_set: mode back to {before}", ok and reply.get("mode") == before, f"reply {reply}")

        reply = c.set_parameters("set-wc", [{"name": "gains.wc", "value": 15.0, "type": "float64"}])
        runs = c.get_parameters("get-2")
        check("allow_set: gains.wc = 15 runs (values from sead's reply: every gain the law now runs)",
              reply.get("gains.wc") == 15.0 and runs.get("gains.wc") == 15.0 and "gains.wo" in runs,
              f"reply {reply}, now {runs}")

        n = len(c.statuses)
        reply = c.set_parameters("set-bad", [{"name": "gains.wc", "value": 1.0e6, "type": "float64"}])
        errors = c.errors_since(n) if c.wait(lambda: c.errors_since(n), 2) else []
        check("an out-of-range gain is refused with sead's error shown to the client",
              any("sead refused" in e and "wc" in e for e in errors) and reply.get("gains.wc") == 15.0,
              f"errors {errors}, reply {reply}")

        reply = c.set_parameters("set-restore", [{"name": "gains.wc", "value": 10.0, "type": "float64"}])
        check("allow_set: gains.wc back to 10", reply.get("gains.wc") == 10.0, f"reply {reply}")

    print(f"test result: {'ok' if failed == 0 else 'FAILED'}. {passed} passed; {failed} failed; "
          f"(live_view.py {'--read-only' if args.read_only else '--allow-set'})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
