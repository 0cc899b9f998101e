"""ur_rtde (PyPI ur-rtde 1.6.5, SDU Robotics' client of UR's RTDE) against
`tactile peer rtde`: RTDEReceiveInterface's handshake (protocol 2, the
controller version, its 58 default outputs at 500 Hz) and >= 1,000 cycles
of values equal to the peer's robot; and RTDEControlInterface against the
peer's dashboard server (29999), real-time script port (30003) and RTDE:
its control script uploaded and run, speedL moving the peer's robot by
v*t less the acceleration ramp, speedStop holding it, stopScript ending
the script, and the script's RTDE watchdog stopping the program when the
commands stop."""

import json
import os
import subprocess
import time

import pytest

rtde_receive = pytest.importorskip("rtde_receive")
rtde_control = pytest.importorskip("rtde_control")

# ur_rtde fixes the port (30004): a loopback address of this test's own.
HOST = "127.0.0.43"
START = [0.41, -0.05, 0.33]
CYCLE_S = 0.002


def tactile_bin():
    path = os.environ.get("TACTILE_BIN", "target/debug/tactile")
    if not os.path.exists(path):
        pytest.skip(f"{path} not built")
    return path


def start_peer(cycles, *extra):
    proc = subprocess.Popen(
        [
            tactile_bin(), "peer", "rtde", "--bind", HOST, "--port", "30004",
            "--start", ",".join(str(x) for x in START), "--cycles", str(cycles),
            "--json", *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    started = json.loads(proc.stdout.readline())
    assert started["addr"] == f"{HOST}:30004", started
    return proc


def wake_overshoot(samples=50, sleep_s=0.001):
    """The median overshoot of `samples` sleeps of `sleep_s`, s: how late
    this host wakes a sleeping thread right now."""
    late = []
    for _ in range(samples):
        t = time.monotonic()
        time.sleep(sleep_s)
        late.append(time.monotonic() - t - sleep_s)
    return sorted(late)[len(late) // 2]


def finish(proc):
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_rtde_receive_streams_the_peers_robot():
    # 3,000 cycles = 6 s of peer: the client's set-up and >= 1,000 cycles.
    proc = start_peer(3000)
    try:
        r = rtde_receive.RTDEReceiveInterface(HOST)
        assert r.isConnected()
        time.sleep(0.1)
        t0 = r.getTimestamp()
        stamps = []
        poses = []
        end = time.time() + 2.5
        while time.time() < end:
            stamps.append(r.getTimestamp())
            poses.append(r.getActualTCPPose())
            time.sleep(0.01)
        t1 = r.getTimestamp()
        mode, safety, runtime = r.getRobotMode(), r.getSafetyMode(), r.getRuntimeState()
        r.disconnect()
    finally:
        report = finish(proc)
    # >= 1,000 controller cycles reached the client (2 ms each).
    cycles = round((t1 - t0) / CYCLE_S)
    assert cycles >= 1000, (t0, t1)
    # Every timestamp is on the peer's 2 ms grid and they never go back.
    for a, b in zip(stamps, stamps[1:]):
        assert b >= a
        assert abs(b / CYCLE_S - round(b / CYCLE_S)) < 1e-6, b
    # The pose is the peer's robot: its start, the tool pointing down
    # (rx = pi), bit for bit (doubles on the wire).
    for p in poses:
        assert p[:3] == START, p
        assert p[3:] == [3.141592653589793, 0.0, 0.0], p
    assert report["position"] == START
    # RUNNING, NORMAL, no program loaded (STOPPED).
    assert (mode, safety, runtime) == (7, 1, 1)
    assert report["cycles"] == 3000
    assert report["refused"] == 0, report


# ur_rtde's RTDEControlInterface also fixes its ports: the dashboard server
# (29999) and the real-time interface (30003) it sends its script to.
CONTROL_PORTS = ("--script-port", "30002", "--realtime-port", "30003",
                 "--dashboard-port", "29999")


def test_rtde_control_speedl_moves_the_peers_robot():
    """RTDEControlInterface's constructor (the dashboard's PolyscopeVersion,
    serial number and remote control; RTDE with its 19 input recipes; its
    control script on 30003, run by the peer), then speedL streamed every
    cycle for 0.5 s, speedStop, a held robot, stopScript."""
    v, accel, decel = 0.02, 0.5, 10.0
    # 4,000 cycles = 8 s of peer: set-up, 0.5 s of speedL, 2 s held.
    proc = start_peer(4000, *CONTROL_PORTS)
    try:
        r = rtde_receive.RTDEReceiveInterface(HOST)
        c = rtde_control.RTDEControlInterface(HOST)
        assert c.isProgramRunning()
        stamp0 = r.getTimestamp()
        p0 = r.getActualTCPPose()
        assert p0[:3] == START, p0
        # ur_rtde's own real-time loop: one speedL per 2 ms cycle.
        t0 = time.monotonic()
        sent = 0
        while time.monotonic() - t0 < 0.5:
            period = c.initPeriod()
            assert c.speedL([v, 0, 0, 0, 0, 0], accel, CYCLE_S)
            sent += 1
            c.waitPeriod(period)
        t_stop = time.monotonic()
        c.speedStop(decel)
        # How late this host wakes a sleeping thread now (waitPeriod sleeps).
        overshoot = wake_overshoot()
        t = t_stop - t0
        time.sleep(0.05)
        p1 = r.getActualTCPPose()
        # Held: read the pose for 1.8 s more, it must not move.
        held = []
        end = time.monotonic() + 1.8
        while time.monotonic() < end:
            held.append(r.getActualTCPPose())
            time.sleep(0.01)
        stamp1 = r.getTimestamp()
        assert c.isProgramRunning()
        c.stopScript()
        running_after = c.isProgramRunning()
        final = r.getActualTCPPose()
        c.disconnect()
        r.disconnect()
    finally:
        report = finish(proc)
    moved = p1[0] - p0[0]
    # v*t, less what the ramp up at `accel` loses (v^2/2a = 0.4 mm), plus
    # what the stop's ramp at `decel` adds (v^2/2d = 0.02 mm).
    expected = v * t - v * v / (2 * accel) + v * v / (2 * decel)
    print(f"speedL: moved {moved * 1e3:.4f} mm in {t:.4f} s, expected "
          f"{expected * 1e3:.4f} mm, {sent} commands, "
          f"{round((stamp1 - stamp0) / CYCLE_S)} cycles")
    # Each end of the motion starts at the controller cycle after the
    # command arrived: up to 2 ms each (v * 4 ms = 0.08 mm), and the
    # controller integrates per 2 ms cycle (v * 2 ms = 0.04 mm): 0.12 mm,
    # 0.18 mm with margin.
    assert abs(moved - expected) < 0.18e-3, (moved, expected, t)
    assert p1[1:] == p0[1:], (p0, p1)
    # At rest once stopped.
    for p in held:
        assert p == p1, (p, p1)
    # The receive interface and the peer's report agree, bit for bit.
    assert final == p1
    assert report["position"] == p1[:3], (report, p1)
    assert report["stopped"] == "rtde_control ended: ur_rtde's stopScript", report
    assert not running_after
    # ~250 speedL cycles on a host that wakes on time; each period is
    # longer by the host's wake-up overshoot (measured just after: its
    # median), and a third of them lost on top. A fixed 200 failed beside a
    # two-thread build (152 commands; 2026-12-24).
    assert sent >= max(100, t / (CYCLE_S + overshoot) * 2 / 3), (sent, t, overshoot)
    # >= 1,000 controller cycles seen by the client.
    assert round((stamp1 - stamp0) / CYCLE_S) >= 1000, (stamp0, stamp1)
    assert report["refused"] == 0, report


def test_rtde_control_watchdog_stops_the_program_when_commands_stop():
    """setWatchdog(25 Hz) (the script's rtde_set_watchdog on
    input_int_register_0, action "stop"): speedL for 0.3 s, then silence;
    the peer stops the program once 40 ms passed without a command, the
    robot decelerates to rest."""
    proc = start_peer(2500, *CONTROL_PORTS)
    try:
        r = rtde_receive.RTDEReceiveInterface(HOST)
        c = rtde_control.RTDEControlInterface(HOST)
        assert c.setWatchdog(25.0)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:
            period = c.initPeriod()
            c.speedL([0.02, 0, 0, 0, 0, 0], 0.5, CYCLE_S)
            c.waitPeriod(period)
        # The host goes silent.
        time.sleep(0.3)
        running = c.isProgramRunning()
        runtime = r.getRuntimeState()
        p1 = r.getActualTCPPose()
        time.sleep(0.1)
        p2 = r.getActualTCPPose()
        c.disconnect()
        r.disconnect()
    finally:
        report = finish(proc)
    print(f"watchdog: {report['stopped']}; robot at {p1[:3]}")
    assert not running
    assert runtime == 1  # STOPPED
    assert report["stopped"].startswith(
        "RTDE watchdog: input_int_register_0 not updated for "), report
    assert report["stopped"].endswith(
        "(minimum frequency 25.0 Hz): program stopped"), report
    # It had moved, and came to rest.
    assert p1[0] > START[0] + 0.002, p1
    assert p1 == p2, (p1, p2)


def test_rtde_control_refuses_a_robot_in_local_control():
    """With the pendant in local control, ur_rtde's constructor stops at
    the dashboard's `is in remote control`."""
    proc = start_peer(500, *CONTROL_PORTS, "--local-control")
    try:
        with pytest.raises(RuntimeError, match="remote control"):
            rtde_control.RTDEControlInterface(HOST)
    finally:
        finish(proc)
