#!/usr/bin/env python3
"""Full-rate telemetry over sead's NDJSON `subscribe`: lines received against the cycles the loop ran.

    subscribe_rate.py --socket /path/sead.sock [--seconds 10] [--decimation 1] [--json]

A measurement, not a test (docs/observability.md quotes it). The loop publishes one sample per cycle;
sead's fan-out drops a subscriber's samples only when its 1024-sample queue is full, and counts none of
that, so drops are found here: cycles run in the window (status before and after) / decimation minus lines
received, and gaps in `t_s` beyond the periods the loop itself missed.
"""

import argparse
import json
import socket
import time


def request(path, line):
    s = socket.socket(socket.AF_UNIX)
    s.settimeout(2)
    s.connect(path)
    s.sendall(line.encode() + b"\n")
    f = s.makefile("rb")
    reply = json.loads(f.readline())
    s.close()
    return reply


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--socket", required=True)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--decimation", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    sub = socket.socket(socket.AF_UNIX)
    sub.settimeout(2)
    sub.connect(args.socket)
    sub.sendall(json.dumps({"cmd": "subscribe", "decimation": args.decimation}).encode() + b"\n")
    f = sub.makefile("rb")
    assert json.loads(f.readline())["ok"]
    f.readline()  # the first line may predate the window's status
    before = request(args.socket, '{"cmd":"status"}')["status"]
    first = json.loads(f.readline())
    n, nbytes, last = 1, 0, first
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        line = f.readline()
        nbytes += len(line)
        last = json.loads(line)
        n += 1
    after = request(args.socket, '{"cmd":"status"}')["status"]
    sub.close()

    cycles = after["cycles"] - before["cycles"]
    missed = after["missed_periods"] - before["missed_periods"]
    period = before["time_s"] / max(before["cycles"] + before["missed_periods"], 1)
    span_cycles = round((last["t_s"] - first["t_s"]) / period)
    expected = span_cycles // args.decimation + 1
    # Periods the loop skipped are no samples; what is left missing is the transport's.
    lost = max(0, expected - n - missed // args.decimation)
    out = {
        "decimation": args.decimation,
        "seconds": args.seconds,
        "lines": n,
        "lines_per_s": n / args.seconds,
        "loop_cycles_per_s": cycles / args.seconds,
        "bytes_per_line": nbytes / max(n - 1, 1),
        "loop_missed_periods": missed,
        "loop_telemetry_dropped": after["telemetry_dropped"] - before["telemetry_dropped"],
        "lost_in_transport": lost,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:24} {v:.1f}" if isinstance(v, float) else f"{k:24} {v}")


if __name__ == "__main__":
    main()
