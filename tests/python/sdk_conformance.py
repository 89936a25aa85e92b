#!/usr/bin/env python3
"""Conformance of the mock servo chain against ROBOTIS's own dynamixel_sdk.

An independent Protocol 2.0 client (not our Rust code) talks to
`ibvs-sim servos --link PATH`: pings every id (unicast and broadcast),
reads the model number, checks EEPROM access rules, switches to velocity
mode, sync-writes goal velocities and sync-reads positions, and checks the
answers. Exits non-zero with a message on the first mismatch.

Usage: sdk_conformance.py PORT [--ids 11,12,13,14,15] [--joints 11,12,13,14]
"""

import argparse
import sys
import time

from dynamixel_sdk import (
    COMM_SUCCESS,
    DXL_HIBYTE,
    DXL_HIWORD,
    DXL_LOBYTE,
    DXL_LOWORD,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

# The SDK times a reply out after 2 x LATENCY_TIMER + 2 ms (34 ms), sized
# for a U2D2's USB latency. On a shared 2-core CI machine the mock's thread
# or this process can be descheduled for longer than that, which would fail
# the test for a reason that has nothing to do with protocol conformance.
# The SDK reads this module global at each call, so widening it here widens
# every packet timeout (to ~400 ms) without changing what is checked.
import dynamixel_sdk.port_handler as _sdk_port_handler  # noqa: E402

_sdk_port_handler.LATENCY_TIMER = 200

MODEL_XM430_W350 = 1020
ADDR_OPERATING_MODE = 11
ADDR_VELOCITY_LIMIT = 44
ADDR_TORQUE_ENABLE = 64
ADDR_GOAL_VELOCITY = 104
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def check_comm(ph, what, result, error, want_error=0):
    if result != COMM_SUCCESS:
        fail(f"{what}: {ph.getTxRxResult(result)}")
    if error != want_error:
        fail(f"{what}: status error {error:#04x}, expected {want_error:#04x}")


def s32(v):
    return v - (1 << 32) if v & 0x80000000 else v


def le32(v):
    v &= 0xFFFFFFFF
    return [DXL_LOBYTE(DXL_LOWORD(v)), DXL_HIBYTE(DXL_LOWORD(v)),
            DXL_LOBYTE(DXL_HIWORD(v)), DXL_HIBYTE(DXL_HIWORD(v))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("port")
    ap.add_argument("--ids", default="11,12,13,14,15")
    ap.add_argument("--joints", default="11,12,13,14")
    ap.add_argument("--baud", type=int, default=1_000_000)
    args = ap.parse_args()
    ids = [int(x) for x in args.ids.split(",")]
    joints = [int(x) for x in args.joints.split(",")]

    port = PortHandler(args.port)
    if not port.openPort():
        fail(f"cannot open {args.port}")
    if not port.setBaudRate(args.baud):
        fail(f"cannot set baud {args.baud}")
    ph = PacketHandler(2.0)
    checks = 0

    # Unicast ping of every id: model number in the reply.
    for i in ids:
        model, res, err = ph.ping(port, i)
        check_comm(ph, f"ping {i}", res, err)
        if model != MODEL_XM430_W350:
            fail(f"ping {i}: model {model}, expected {MODEL_XM430_W350}")
        checks += 1
    # A missing id times out rather than answering.
    _, res, _ = ph.ping(port, 1)
    if res == COMM_SUCCESS:
        fail("ping of absent id 1 was answered")
    checks += 1

    # Broadcast ping: every servo answers.
    found, res = ph.broadcastPing(port)
    if res != COMM_SUCCESS:
        fail(f"broadcast ping: {ph.getTxRxResult(res)}")
    if sorted(found) != sorted(ids):
        fail(f"broadcast ping found {sorted(found)}, expected {sorted(ids)}")
    for i, (model, fw) in found.items():
        if model != MODEL_XM430_W350:
            fail(f"broadcast ping {i}: model {model}")
    checks += 1

    # Model number by read.
    for i in ids:
        model, res, err = ph.read2ByteTxRx(port, i, 0)
        check_comm(ph, f"read model {i}", res, err)
        if model != MODEL_XM430_W350:
            fail(f"read model {i}: {model}")
        checks += 1

    # EEPROM is writable with torque off, refused (Access Error) with torque on.
    j0 = joints[0]
    res, err = ph.write1ByteTxRx(port, j0, ADDR_OPERATING_MODE, 1)
    check_comm(ph, "operating mode with torque off", res, err)
    res, err = ph.write1ByteTxRx(port, j0, ADDR_TORQUE_ENABLE, 1)
    check_comm(ph, "torque on", res, err)
    res, err = ph.write1ByteTxRx(port, j0, ADDR_OPERATING_MODE, 3)
    check_comm(ph, "operating mode with torque on", res, err, ERR_ACCESS)
    mode, res, err = ph.read1ByteTxRx(port, j0, ADDR_OPERATING_MODE)
    check_comm(ph, "read operating mode", res, err)
    if mode != 1:
        fail(f"operating mode changed to {mode} despite the access error")
    res, err = ph.write1ByteTxRx(port, j0, ADDR_TORQUE_ENABLE, 0)
    check_comm(ph, "torque off", res, err)
    checks += 4

    # All joints: velocity mode, torque on.
    for i in joints:
        res, err = ph.write1ByteTxRx(port, i, ADDR_OPERATING_MODE, 1)
        check_comm(ph, f"operating mode {i}", res, err)
        res, err = ph.write1ByteTxRx(port, i, ADDR_TORQUE_ENABLE, 1)
        check_comm(ph, f"torque on {i}", res, err)
    limit, res, err = ph.read4ByteTxRx(port, j0, ADDR_VELOCITY_LIMIT)
    check_comm(ph, "read velocity limit", res, err)
    if limit != 200:
        fail(f"velocity limit {limit}, expected 200")
    # A goal beyond the limit is refused with Data Limit Error.
    res, err = ph.write4ByteTxRx(port, j0, ADDR_GOAL_VELOCITY, limit + 1)
    check_comm(ph, "goal velocity over the limit", res, err, ERR_DATA_LIMIT)
    checks += 2

    # Sync read of positions before.
    def sync_read(addr):
        gsr = GroupSyncRead(port, ph, addr, 4)
        for i in joints:
            if not gsr.addParam(i):
                fail(f"sync read addParam {i}")
        res = gsr.txRxPacket()
        if res != COMM_SUCCESS:
            fail(f"sync read {addr}: {ph.getTxRxResult(res)}")
        out = {}
        for i in joints:
            if not gsr.isAvailable(i, addr, 4):
                fail(f"sync read {addr}: no data for {i}")
            out[i] = s32(gsr.getData(i, addr, 4))
        return out

    p0 = sync_read(ADDR_PRESENT_POSITION)
    for i, p in p0.items():
        if abs(p - 2048) > 2:
            fail(f"initial position of {i} is {p}, expected ~2048 (0 rad)")
    goals = {i: (40 if k % 2 == 0 else -40) for k, i in enumerate(joints)}
    gsw = GroupSyncWrite(port, ph, ADDR_GOAL_VELOCITY, 4)
    for i, g in goals.items():
        if not gsw.addParam(i, le32(g)):
            fail(f"sync write addParam {i}")
    res = gsw.txPacket()
    if res != COMM_SUCCESS:
        fail(f"sync write: {ph.getTxRxResult(res)}")
    t0 = time.monotonic()
    time.sleep(0.3)
    vel = sync_read(ADDR_PRESENT_VELOCITY)
    p1 = sync_read(ADDR_PRESENT_POSITION)
    dt = time.monotonic() - t0
    for i, g in goals.items():
        if vel[i] != g:
            fail(f"present velocity of {i} is {vel[i]}, expected {g}")
        moved = p1[i] - p0[i]
        # 40 units * 0.229 rev/min = 9.16 rev/min = 625 ticks/s.
        expected = g * 0.229 / 60.0 * 4096.0 * dt
        if moved * g <= 0 or abs(moved) < 0.5 * abs(expected) or abs(moved) > 1.5 * abs(expected) + 20:
            fail(f"joint {i} moved {moved} ticks in {dt:.3f} s, expected ~{expected:.0f}")
        checks += 2

    # Stop and torque off again.
    gsw.clearParam()
    for i in joints:
        gsw.addParam(i, le32(0))
    gsw.txPacket()
    vel = sync_read(ADDR_PRESENT_VELOCITY)
    if any(v != 0 for v in vel.values()):
        fail(f"velocities after stop: {vel}")
    for i in joints:
        res, err = ph.write1ByteTxRx(port, i, ADDR_TORQUE_ENABLE, 0)
        check_comm(ph, f"torque off {i}", res, err)
    checks += 1

    port.closePort()
    print(f"sdk_conformance: {checks} checks passed")


if __name__ == "__main__":
    main()
