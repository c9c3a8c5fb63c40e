#!/usr/bin/env python3
"""Read `seactl frames` output (candump's log format with a direction flag) with cantools, a CAN toolkit
sead did not write, and check it against the running daemon's configuration.

  frames_check.py FRAMES.log SENSOR.dbc NODE_ID

cantools' log parser must take every CAN line; the sensor board's frames decode with the project's DBC
(config/sensor_board.dbc) into plausible ADC values with the sample counter counting up by one per frame;
one SYNC (0x080, sent) per cycle before the board's frame; the drive's RPDO1 out and TPDO1 in. Prints one
line of figures; exits non-zero naming the first check that failed.
"""

import sys

import cantools
from cantools.logreader import Parser

from mcap_check import check


def main(log_path, dbc_path, node_id):
    db = cantools.database.load_file(dbc_path)
    sample = db.get_message_by_name("SensorSample")
    frames = []
    with open(log_path) as log:
        for line, f in Parser(log).iterlines(keep_unknowns=True):
            if not line.strip():
                continue
            check(f is not None, f"cantools parses the line: {line!r}")
            check(f.channel == "can0", f"channel can0: {line!r}")
            direction = line.split()[-1]
            check(direction in ("T", "R"), f"direction flag: {line!r}")
            frames.append((f.timestamp.timestamp(), f.frame_id, bytes(f.data), direction))
    check(len(frames) > 1000, f"{len(frames)} frames")
    syncs = [f for f in frames if f[1] == 0x080]
    check(syncs and all(d == "T" and data == b"" for _t, _i, data, d in syncs), "SYNCs are sent, empty")
    boards = [f for f in frames if f[1] == sample.frame_id]
    check(all(d == "R" for *_x, d in boards), "the board's frames are received")
    check(len(boards) >= len(syncs) - 2, f"{len(boards)} board frames for {len(syncs)} SYNCs")
    counters = []
    for _t, _i, data, _d in boards:
        v = sample.decode(data)
        check(0 <= v["SpringPotAdc"] <= 4095 and 0 <= v["JointPotAdc"] <= 4095, f"ADC values: {v}")
        counters.append(v["SampleCounter"])
    steps = [(b - a) % 256 for a, b in zip(counters, counters[1:])]
    check(all(s == 1 for s in steps), f"the board's counter counts by one: {sorted(set(steps))}")
    rpdo = [f for f in frames if f[1] == 0x200 + node_id]
    tpdo = [f for f in frames if f[1] == 0x180 + node_id]
    check(rpdo and all(d == "T" for *_x, d in rpdo), "the drive's RPDO1 is sent")
    check(tpdo and all(d == "R" for *_x, d in tpdo), "the drive's TPDO1 is received")
    times = [f[0] for f in frames]
    check(all(a <= b for a, b in zip(times, times[1:])), "loop times do not go back")
    span = times[-1] - times[0]
    print(f"frames: {len(frames)} lines parsed by cantools {cantools.__version__}: {len(syncs)} SYNC, "
          f"{len(boards)} sensor frames decoded with the DBC (counter +1 each), {len(rpdo)} RPDO1, "
          f"{len(tpdo)} TPDO1 over {span:.3f} s")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print(__doc__)
        sys.exit(2)
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
