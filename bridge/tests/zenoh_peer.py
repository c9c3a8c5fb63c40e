#!/usr/bin/env python3
"""A zenoh peer in a process of its own, beside sead and sead-bridge (scripts/zenoh-tests.sh): what the
zenoh face publishes, decoded by an independent CDR implementation (rosbags, with bridge/msg/*.msg
registered in its type system), and what it accepts (setpoints under sead's lease, one commander at a
time). Subcommands:

  check      telemetry rate and cycle gaps, the estimates (F̂' included) against sead's lines, joint_states, events, the status queryable, setpoint → reference,
             setpoint → telemetry round trip (p50/p99), a commander's SIGSTOP, a second commander
  commander  declare a commander token and stream one setpoint (used by `check` as a child process)
"""

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MSG_DIR = Path(__file__).resolve().parent.parent / "msg"


def typestore():
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for msg in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"sead_msgs/msg/{msg.stem}"))
    store.register(types)
    return store


TS = typestore()


def decode(payload, typename):
    return TS.deserialize_cdr(bytes(payload), typename)


def encode(typename, **fields):
    return bytes(TS.serialize_cdr(TS.types[typename](**fields), typename))


def open_session(endpoint):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def fail(msg):
    print(f"[zenoh_peer] FAIL: {msg}", flush=True)
    sys.exit(1)


def say(msg):
    print(f"[zenoh_peer] {msg}", flush=True)


def sead(sock_path, req):
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(2)
    s.connect(sock_path)
    s.sendall((json.dumps(req) + "\n").encode())
    reply = json.loads(s.makefile("rb").readline())
    s.close()
    return reply


def sead_status(sock_path):
    return sead(sock_path, {"cmd": "status"})["status"]


def sead_lines(sock_path, count):
    """`count` telemetry lines (every cycle) straight from sead's socket (the bridge is not involved), by
    cycle."""
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(5)
    s.connect(sock_path)
    s.sendall(json.dumps({"cmd": "subscribe", "decimation": 1}).encode() + b"\n")
    f = s.makefile("rb")
    if not json.loads(f.readline()).get("ok"):
        fail("sead refused a direct subscription")
    lines = [json.loads(f.readline()) for _ in range(count)]
    s.close()
    return {m["cycle"]: m for m in lines}


class Commander:
    """A commander: its liveliness token and publishers; each command carries its name."""

    def __init__(self, session, prefix, axis, name):
        self.name = name.encode()
        self.token = session.liveliness().declare_token(f"{prefix}/commander/{name}")
        self.setpoint = session.declare_publisher(f"{prefix}/{axis}/setpoint")
        self.mode = session.declare_publisher(f"{prefix}/{axis}/mode")

    def set_mode(self, mode):
        payload = encode("sead_msgs/msg/Mode", mode=mode, stiffness_nm_per_deg=0.0)
        self.mode.put(payload, attachment=self.name)

    def force(self, force_n):
        self.setpoint.put(encode("std_msgs/msg/Float64", data=float(force_n)), attachment=self.name)

    def close(self):
        self.token.undeclare()


def commander_main(args):
    session = open_session(args.endpoint)
    c = Commander(session, args.prefix, args.axis, args.name)
    time.sleep(0.3)  # the token reaches the bridge before the first command
    c.set_mode("tracking")
    print("streaming", flush=True)
    while True:
        c.force(args.force)
        time.sleep(args.period_ms / 1000)


def wait_until(what, seconds, pred, step=0.005):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(step)
    fail(f"{what} (waited {seconds} s)")


def check_main(args):
    prefix, axis, sock = args.prefix, args.axis, args.socket
    session = open_session(args.endpoint)
    lock = threading.Lock()
    telemetry = []  # (monotonic receive time, decoded message)
    joint_states, events = [], []

    def on_telemetry(sample):
        msg = decode(sample.payload.to_bytes(), "sead_msgs/msg/AxisTelemetry")
        with lock:
            telemetry.append((time.monotonic(), msg))

    def on_joints(sample):
        with lock:
            joint_states.append(decode(sample.payload.to_bytes(), "sensor_msgs/msg/JointState"))

    def on_event(sample):
        with lock:
            events.append(decode(sample.payload.to_bytes(), "rcl_interfaces/msg/Log").msg)

    subs = [
        session.declare_subscriber(f"{prefix}/{axis}/telemetry", on_telemetry),
        session.declare_subscriber(f"{prefix}/joint_states", on_joints),
        session.declare_subscriber(f"{prefix}/events", on_event),
    ]
    bridge_token = session.liveliness().get(f"{prefix}/bridge", timeout=3.0)
    if not [r for r in bridge_token if r.ok is not None]:
        fail(f"no liveliness token {prefix}/bridge")

    # 1. Telemetry at the configured rate, no gaps in the cycle counter. A period the loop itself missed
    # (it skips them and stays on its grid; sead's `missed_periods`) has no sample to lose: a step is a gap
    # only beyond those, and sead must have dropped none of the bridge's samples (`telemetry_dropped`).
    time.sleep(1.0)
    before = sead_status(sock)
    with lock:
        telemetry.clear()
    window = args.seconds
    time.sleep(window)
    with lock:
        got = list(telemetry)
    after = sead_status(sock)
    cycles = [m.cycle for _, m in got]
    rate = len(got) / window
    expected = 1000 / args.decimation
    steps = [b - a for a, b in zip(cycles, cycles[1:])]
    skipped = sum(s // args.decimation - 1 for s in steps if s != args.decimation)
    missed = after["missed_periods"] - before["missed_periods"]
    dropped = after["telemetry_dropped"] - before["telemetry_dropped"]
    say(f"telemetry: {len(got)} samples in {window} s ({rate:.0f}/s, configured {expected:.0f}/s), "
        f"cycles {cycles[0] if cycles else '-'}..{cycles[-1] if cycles else '-'}; samples missing "
        f"{skipped}, periods the loop missed meanwhile {missed}, samples sead dropped {dropped}")
    if rate < 0.9 * expected:
        fail(f"telemetry at {rate:.0f}/s, below 90 % of {expected:.0f}/s")
    if any(s <= 0 or s % args.decimation for s in steps):
        fail(f"cycle steps out of order or off the decimation: {sorted(set(steps))[:10]}")
    if skipped > missed or dropped:
        fail(f"gaps in the cycle counter: {skipped} samples missing, the loop missed {missed} periods, "
             f"sead dropped {dropped} samples")
    m = got[-1][1]
    if m.axis != axis or m.state not in ("disabled", "enabled", "fault") or m.mode not in (
            "tracking", "zero-force", "impedance"):
        fail(f"telemetry fields: {m}")
    print("test result: ok. 1 passed; 0 failed; (zenoh_peer.py: telemetry at the configured rate, "
          "no cycle gaps, decoded by rosbags)")

    # The estimates of the same cycles as sead wrote them: d_hat, alpha_hat and F̂' (force_rate_hat), each
    # in its own field, equal to the bit (the bridge parses sead's lines with serde_json's float_roundtrip). The
    # zenoh subscriber goes on meanwhile: the samples it gets in these 0.5 s are among sead's lines.
    direct = sead_lines(sock, 500)
    with lock:
        ours = {m.cycle: m for _, m in telemetry if m.cycle in direct}
    fields = ("d_hat", "alpha_hat", "force_rate_hat")
    wrong = [(c, f, getattr(m, f), direct[c][f]) for c, m in ours.items() for f in fields
             if getattr(m, f) != direct[c][f]]
    moving = any(direct[c]["force_rate_hat"] != 0 for c in ours)
    say(f"estimates: {len(ours)} cycles both from zenoh and from sead's socket; force_rate_hat e.g. "
        f"{[round(m.force_rate_hat, 3) for m in list(ours.values())[:3]]}")
    if not ours or wrong or not moving:
        fail(f"estimates differ from sead's lines ({len(ours)} common cycles, F̂' nonzero: {moving}): "
             f"{wrong[:5]}")
    print("test result: ok. 1 passed; 0 failed; (zenoh_peer.py: d_hat, alpha_hat, force_rate_hat as sead "
          "wrote them)")

    with lock:
        js = list(joint_states)
    if not js or list(js[-1].name) != [axis] or len(js[-1].effort) != 1:
        fail(f"joint_states: {js[-1] if js else 'none received'}")
    replies = [r.ok for r in session.get(f"{prefix}/status", timeout=3.0) if r.ok is not None]
    if not replies:
        fail("no reply from the status queryable")
    st = decode(replies[0].payload.to_bytes(), "sead_msgs/msg/Status")
    if st.state not in ("disabled", "enabled") or list(st.axis_names) != [axis] or not st.connected:
        fail(f"status from the queryable: {st}")
    json.loads(st.status_json)
    print("test result: ok. 1 passed; 0 failed; (zenoh_peer.py: joint_states and the status queryable "
          "decoded by rosbags)")

    # 2. A setpoint the loop applies; the round trip setpoint → telemetry.
    r = sead(sock, {"cmd": "enable"})
    if not r["ok"]:
        fail(f"enable: {r}")
    me = Commander(session, prefix, axis, "rtt")
    time.sleep(0.3)
    me.set_mode("tracking")
    target = 5.0
    hold_until = time.monotonic() + 1.0
    while time.monotonic() < hold_until:
        me.force(target)
        time.sleep(0.02)
    status = sead_status(sock)
    if abs(status["reference_n"] - target) > 0.5 or status["lease"]["state"] != "held":
        fail(f"after the setpoint {target} N: reference_n {status['reference_n']}, lease {status['lease']}")
    say(f"setpoint {target} N: sead's reference {status['reference_n']:.3f} N, lease {status['lease']['state']}")
    zst = decode([r.ok for r in session.get(f"{prefix}/status", timeout=3.0) if r.ok][0].payload.to_bytes(),
                 "sead_msgs/msg/Status")
    if zst.commanders != 1:
        fail(f"the zenoh status shows {zst.commanders} commanders, expected 1")
    print("test result: ok. 1 passed; 0 failed; (zenoh_peer.py: a setpoint over zenoh is the loop's "
          "reference, under sead's lease)")

    rtts = []
    values = (5.0, 7.0)
    for k in range(args.rtt_samples):
        new = values[(k + 1) % 2]
        old = values[k % 2]
        # Hold the old target until the reference is within 0.05 N of it (the prefilter is 2nd order).
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            me.force(old)
            with lock:
                last = telemetry[-1][1].ref_n if telemetry else None
            if last is not None and abs(last - old) < 0.05:
                break
            time.sleep(0.02)
        with lock:
            mark = len(telemetry)
        t0 = time.monotonic()
        me.force(new)
        # The first sample whose reference leaves its straight-line trend towards the new target.
        found = None
        end = t0 + 1.0
        while found is None and time.monotonic() < end:
            time.sleep(0.001)
            with lock:
                seen = telemetry[max(mark - 2, 0):]
            for i in range(2, len(seen)):
                (_, a), (_, b), (t, c) = seen[i - 2], seen[i - 1], seen[i]
                predicted = b.ref_n + (b.ref_n - a.ref_n)
                if (c.ref_n - predicted) * (new - old) > 2e-4 and t >= t0:
                    found = t
                    break
        if found is None:
            fail(f"no telemetry showed the setpoint {new} N within 1 s")
        rtts.append((found - t0) * 1e3)
    rtts.sort()
    p50 = statistics.median(rtts)
    p99 = rtts[min(len(rtts) - 1, int(round(0.99 * (len(rtts) - 1))))]
    say(f"setpoint → telemetry round trip over {len(rtts)} steps: p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
        f"max {rtts[-1]:.2f} ms (decimation {args.decimation})")
    print(f"test result: ok. 1 passed; 0 failed; (zenoh_peer.py: round trip p50 {p50:.2f} ms p99 {p99:.2f} ms)")

    # The token undeclared: the lease lapses into the fallback.
    me.close()
    t_gone = time.monotonic()
    wait_until("the lease to lapse after the commander's token went", 2.0,
               lambda: sead_status(sock)["lease"]["state"] == "expired")
    say(f"token undeclared → lease expired after {(time.monotonic() - t_gone) * 1e3:.0f} ms")

    # 3. A commander stopped by SIGSTOP: the lease lapses into its fallback within max_silence_ms.
    def spawn(name, force):
        p = subprocess.Popen([sys.executable, __file__, "commander", "--endpoint", args.endpoint,
                              "--prefix", prefix, "--axis", axis, "--name", name, "--force", str(force)],
                             stdout=subprocess.PIPE, text=True)
        if p.stdout.readline().strip() != "streaming":
            fail(f"commander {name} did not start")
        return p

    children = []
    try:
        child = spawn("stopme", 8.0)
        children.append(child)
        wait_until("the child commander's setpoint to be the reference", 3.0,
                   lambda: sead_status(sock)["lease"]["state"] == "held"
                   and abs(sead_status(sock)["reference_n"] - 8.0) < 0.5)
        os.kill(child.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        st = wait_until("the lease to lapse after SIGSTOP", 2.0,
                        lambda: (lambda s: s if s["lease"]["state"] == "expired" else None)(sead_status(sock)),
                        step=0.002)
        lapse_ms = (time.monotonic() - t_stop) * 1e3
        fallback = st["lease"]["fallback"]
        say(f"commander SIGSTOPped → lease {st['lease']['state']} ({st['lease']['reason']}) after "
            f"{lapse_ms:.0f} ms (max_silence_ms {args.max_silence_ms}); fallback {fallback}, mode {st['mode']}")
        if lapse_ms > args.max_silence_ms + args.poll_slack_ms:
            fail(f"the lease lapsed {lapse_ms:.0f} ms after SIGSTOP: more than max_silence_ms "
                 f"{args.max_silence_ms} (+{args.poll_slack_ms} ms polling slack)")
        # One status is one boundary's view: the loop publishes the lease with the states and modes its
        # fallback set, inside one sequence lock, and status reads through it.
        if fallback == "zero-force" and st["mode"] != "zero-force":
            fail(f"the status that shows the lease expired shows mode {st['mode']}, not its fallback")
        # Resumed with its old token, it is refused: the axis stays in its fallback.
        os.kill(child.pid, signal.SIGCONT)
        time.sleep(0.5)
        st = sead_status(sock)
        if st["lease"]["state"] != "expired" or abs(st["reference_n"] - 8.0) < 0.5:
            fail(f"the resumed commander took the axis back: {st['lease']}, reference {st['reference_n']}")
        child.kill()
        child.wait()
        print(f"test result: ok. 1 passed; 0 failed; (zenoh_peer.py: SIGSTOPped commander → lease lapsed "
              f"into {fallback} after {lapse_ms:.0f} ms; resumed, refused)")

        # 4. A second commander on the same key is refused (and the first one's lease lapses).
        with lock:
            events.clear()
        first = spawn("first", 6.0)
        children.append(first)
        wait_until("the first commander to hold the lease", 3.0,
                   lambda: sead_status(sock)["lease"]["state"] == "held"
                   and abs(sead_status(sock)["reference_n"] - 6.0) < 0.5)
        second = spawn("second", -6.0)
        children.append(second)
        wait_until("the lease to lapse with two commanders", 3.0,
                   lambda: sead_status(sock)["lease"]["state"] == "expired")
        time.sleep(0.5)
        st = sead_status(sock)
        if st["reference_n"] < -0.5 or st["lease"]["state"] != "expired":
            fail(f"the second commander's setpoint reached the loop: reference {st['reference_n']}, "
                 f"{st['lease']}")
        with lock:
            said = list(events)
        if not any("second commander" in e for e in said) or not any("2 commanders are live" in e for e in said):
            fail(f"the refusal was not reported on {prefix}/events: {said}")
        print("test result: ok. 1 passed; 0 failed; (zenoh_peer.py: a second commander refused and reported, "
              "the lease lapsed)")
    finally:
        for p in children:
            try:
                os.kill(p.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
            p.kill()
            p.wait()
    sead(sock, {"cmd": "disable"})
    if args.json_out:
        Path(args.json_out).write_text(json.dumps({"rtt_ms": rtts, "p50": p50, "p99": p99, "lapse_ms": lapse_ms}))
    for s in subs:
        s.undeclare()
    session.close()


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("check", "commander"):
        p = sub.add_parser(name)
        p.add_argument("--endpoint", required=True)
        p.add_argument("--prefix", required=True, help="sead/<instance>")
        p.add_argument("--axis", default="sea")
    c = sub.choices["check"]
    c.add_argument("--socket", required=True)
    c.add_argument("--decimation", type=int, required=True)
    c.add_argument("--max-silence-ms", type=int, required=True)
    c.add_argument("--seconds", type=float, default=3.0)
    c.add_argument("--rtt-samples", type=int, default=40)
    c.add_argument("--poll-slack-ms", type=int, default=50)
    c.add_argument("--json-out")
    m = sub.choices["commander"]
    m.add_argument("--name", required=True)
    m.add_argument("--force", type=float, required=True)
    m.add_argument("--period-ms", type=float, default=20)
    args = ap.parse_args()
    (check_main if args.cmd == "check" else commander_main)(args)


if __name__ == "__main__":
    main()
