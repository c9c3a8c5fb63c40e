#!/usr/bin/env python3
"""SOEM (through pysoem) against `sea-sim ethercat` on the other end of a veth pair: scan and identity,
SDO read and abort, PDO mapping read by SOEM itself, SAFE-OP -> OP, 1000 cycles of process data at 1 kHz
with the expected working counter. Run by scripts/ethercat-tests.sh with SEAD_ETHERCAT_IFACE set."""

import os
import struct
import sys
import time

import pysoem

PRODUCT = 0x5EA0_0001


def main() -> int:
    master = pysoem.Master()
    master.open(os.environ["SEAD_ETHERCAT_IFACE"])
    try:
        found = master.config_init()
        assert found == 1, f"found {found} SubDevices"
        sd = master.slaves[0]
        assert sd.id == PRODUCT, hex(sd.id)
        # The SII identity is the object dictionary's 0x1018.
        assert struct.unpack("<I", sd.sdo_read(0x1018, 1))[0] == sd.man
        assert struct.unpack("<I", sd.sdo_read(0x1018, 2))[0] == sd.id
        print(f"soem: found '{sd.name}' vendor {sd.man:#010x} product {sd.id:#010x}")
        assert struct.unpack("<I", sd.sdo_read(0x1000, 0))[0] == 0x0002_0192
        try:
            sd.sdo_read(0x2FFF, 0)
            raise AssertionError("no abort for an unknown object")
        except pysoem.SdoError as e:
            assert e.abort_code == 0x0602_0000, hex(e.abort_code)
        sd.sdo_write(0x6060, 0, bytes([10]))  # cyclic synchronous torque
        master.config_map()
        assert (len(sd.output), len(sd.input)) == (4, 17), (len(sd.output), len(sd.input))
        assert master.state_check(pysoem.SAFEOP_STATE, 50_000) == pysoem.SAFEOP_STATE, "SAFE-OP"
        master.state = pysoem.OP_STATE
        master.write_state()
        for _ in range(200):
            master.send_processdata()
            master.receive_processdata(2000)
            if master.state_check(pysoem.OP_STATE, 1000) == pysoem.OP_STATE:
                break
        master.read_state()
        assert sd.state == pysoem.OP_STATE, f"state {sd.state:#x}, AL status code {sd.al_status:#06x}"
        expected = master.expected_wkc
        bad = lost = 0
        # Fault reset first (an earlier MainDevice may have left the drive in fault), then enable.
        steps = [0x0000, 0x0080, 0x0006, 0x0007, 0x000F]
        for k in range(1000):
            sd.output = struct.pack("<Hh", steps[min(k // 10, 4)], 250)
            master.send_processdata()
            # 10 ms: on this shared, non-RT VM a debug-build round trip can exceed 2 ms now and then.
            wkc = master.receive_processdata(10_000)
            if wkc < 0:
                lost += 1
            elif wkc != expected:
                bad += 1
            time.sleep(0.001)
        statusword, torque = struct.unpack("<Hh", sd.input[0:4])
        print(f"soem: OP, expected working counter {expected}, {bad} mismatches and {lost} timeouts in 1000 cycles, "
              f"statusword {statusword:#06x}, torque actual {torque}")
        assert expected == 3 and bad == 0 and lost == 0
        assert statusword & 0x6F == 0x27 and 150 <= torque <= 300
        master.state = pysoem.INIT_STATE
        master.write_state()
    finally:
        master.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
