"""ABB EGM: abb-robot-client's EGM class (PyPI `abb-robot-client` 0.4.0,
the sensor side: it binds the sensor port, receives EgmRobot, answers
EgmSensor to the sender) against `tactile peer egm`, the simulated
controller in pose mode (EGMActPose/EGMRunPose).

The peer sends EgmRobot every 4 ms to the client's port; the client's
send_to_robot_cart answers (with and without speedRef) must move the
peer's robot as EGM's position controller does, the poses it reads must
be the peer's, and its joint answers (send_to_robot, for EGMRunJoint)
must not move a robot in pose mode."""

import json
import math
import os
import pathlib
import socket
import subprocess

import pytest

egm = pytest.importorskip("abb_robot_client.egm")

ROOT = pathlib.Path(__file__).resolve().parents[2]
TACTILE = os.environ.get("TACTILE_BIN", str(ROOT / "target" / "debug" / "tactile"))
CYCLE_S = 0.004
# The peer's EGM position gain (its default), 1/s.
GAIN = 10.0
CYCLES = 1300


def free_udp_port():
    # EGM binds ('', port): a port nobody holds on any address.
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def receive(client, timeout=0.5):
    ok, state = client.receive_from_robot(timeout)
    return state if ok else None


def test_abb_robot_client_streams_against_the_peer_and_moves_its_robot():
    port = free_udp_port()
    client = egm.EGM(port=port)
    peer = subprocess.Popen(
        [TACTILE, "peer", "egm", "--sensor", f"127.0.0.1:{port}", "--cycles", str(CYCLES), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        started = json.loads(peer.stdout.readline())
        assert started["peer"] == "egm" and started["sensor"] == f"127.0.0.1:{port}"
        first = receive(client, 5.0)
        assert first is not None, "no EgmRobot from the peer"
        # The handshake: EGM running, motors on, RAPID running; the pose
        # the peer starts at (mm) pointing down (w, x, y, z).
        assert first.rapid_running and first.motors_on
        assert first.robot_message.mciState.state == first.robot_message.mciState.MCI_RUNNING
        pos, quat = first.cartesian
        assert list(pos) == [450.0, 0.0, 350.0]
        assert list(quat) == [0.0, 1.0, 0.0, 0.0]
        # The peer serves no joint feedback (pose mode model).
        assert len(first.joint_angles) == 0

        seqnos = [first.robot_message.header.seqno]
        states = [first]
        v = [20.0, -10.0, 5.0]  # mm/s

        def step(send):
            # The newest cycle: a sensor that fell behind answers the
            # newest, not a backlog.
            s = receive(client)
            assert s is not None, f"the peer fell silent after {len(states)} cycles"
            while s is not None:
                seqnos.append(s.robot_message.header.seqno)
                states.append(s)
                s = receive(client, 0)
            send(states[-1])
            return states[-1]

        # 1. 400 cycles of pose + speedRef: the pose one cycle ahead.
        a = len(states) - 1
        for _ in range(400):
            step(lambda s: client.send_to_robot_cart(
                [p + vi * CYCLE_S for p, vi in zip(s.cartesian[0], v)], s.cartesian[1],
                speed_ref=v + [0.0, 0.0, 0.0]))
        b = states[-1]
        phase1 = states[a:]
        # 2. A 5 mm step in y without speedRef: EGM converges with its gain.
        target = list(b.cartesian[0])
        target[1] += 5.0
        for _ in range(200):
            step(lambda s: client.send_to_robot_cart(target, s.cartesian[1]))
        c = states[-1]
        # 3. Joint answers (EGMRunJoint's): pose mode does not move.
        for _ in range(50):
            step(lambda s: client.send_to_robot([0.0, 10.0, 20.0, 0.0, 30.0, 0.0]))
        d = states[-1]
        # 4. Hold (the measured pose, zero speed) until the peer ends.
        while True:
            s = receive(client)
            if s is None:
                break
            seqnos.append(s.robot_message.header.seqno)
            states.append(s)
            client.send_to_robot_cart(s.cartesian[0], s.cartesian[1], speed_ref=[0.0] * 6)
        out, err = peer.communicate(timeout=10)
    finally:
        client.close()
        if peer.poll() is None:
            peer.kill()
            peer.wait()
    report = json.loads(out.strip().splitlines()[-1])

    assert len(states) >= 1000, len(states)
    # The header's seqno counts the cycles, one by one.
    assert seqnos == list(range(seqnos[0], seqnos[0] + len(seqnos))), "gaps in seqno"
    # 1. The pose is one cycle ahead and speedRef its feed-forward: a cycle
    # answered in time moves the robot exactly v*cycle. One answered late
    # (the client descheduled past the 4 ms) moves it nothing, and one
    # after cycles the controller skipped (its own thread descheduled:
    # header.tm jumps) moves it by less than v times the controller's
    # elapsed time. Both are the host's doing and the peer counts them
    # (late, overruns), so the steps that are not exact are bounded by its
    # counts, not by a fixed share: a clean-clone run on an idle machine
    # whose 1 ms sleeps woke up to 15 ms late (2026-12-24) saw more than
    # the 15 % once allowed.
    exact = 0
    inexact_s = 0.0
    for s0, s1 in zip(phase1, phase1[1:]):
        step_mm = [p1 - p0 for p0, p1 in zip(s0.cartesian[0], s1.cartesian[0])]
        # The controller's clock (header.tm, ms) between the two cycles.
        elapsed_s = (s1.robot_message.header.tm - s0.robot_message.header.tm) * 1e-3
        if all(abs(di - vi * CYCLE_S) < 1e-9 for di, vi in zip(step_mm, v)):
            exact += 1
        else:
            inexact_s += elapsed_s
            # Never more than the controller's own clock allows: its
            # elapsed time and one cycle more (a late answer's), plus the
            # clock's 1 ms rounding.
            bound = math.dist(v, [0, 0, 0]) * (elapsed_s + CYCLE_S + 1e-3)
            assert math.dist(step_mm, [0, 0, 0]) <= bound + 1e-9, (step_mm, elapsed_s)
    inexact = len(phase1) - 1 - exact
    # Each late or skipped-over cycle spoils at most two steps (its own and
    # the catch-up); and most are exact whatever the host (the client
    # drives the robot at all).
    assert inexact <= 2 * (report["late"] + report["overruns"]), (inexact, report)
    assert exact >= 0.5 * (len(phase1) - 1), (exact, len(phase1))
    # And in all, v*t on the controller's clock, short by at most v times
    # the time of the inexact steps (exact ones contribute v*cycle each).
    dt = (b.robot_message.header.tm - phase1[0].robot_message.header.tm) * 1e-3
    moved = [pb - pa for pa, pb in zip(phase1[0].cartesian[0], b.cartesian[0])]
    for m, vi in zip(moved, v):
        assert abs(m - vi * dt) <= abs(vi) * (inexact_s + CYCLE_S + 1e-3) + 1e-9, (moved, v, dt, inexact_s)
    # 2. A step decays as exp(-K t) toward the target. The first step
    # answer covers the cycle after b (b's own answer, phase 1's last,
    # moved y by v*cycle), so the error starts at 5 mm - v_y*cycle and
    # decays over n-1 cycles: 200 cycles (8 time constants) leave 1.8 um.
    # Cycles on the controller's clock (header.tm): a skipped cycle, never
    # sent, still decays the error.
    n = round((c.robot_message.header.tm - b.robot_message.header.tm) * 1e-3 / CYCLE_S)
    remaining = target[1] - c.cartesian[0][1]
    expected = (5.0 - v[1] * CYCLE_S) * math.exp(-GAIN * CYCLE_S * (n - 1))
    # Exact when the answers around the switch were in time; one late
    # answer shifts the decay by a cycle (a factor exp(K*cycle) = 1.04).
    decay = math.exp(GAIN * CYCLE_S)
    assert expected / decay - 1e-9 <= remaining <= expected * decay + 1e-9, (remaining, expected, n)
    # 3. Joint answers leave the pose where the step ended (within the
    # step's decay over those 50 cycles: < 2 um).
    assert all(abs(pd - pc) < 2e-3 for pc, pd in zip(c.cartesian[0], d.cartesian[0]))
    # The peer's robot is where the client read it last (it held still).
    last = states[-1].cartesian[0]
    # CYCLES of the controller's clock: sent, or skipped while the host
    # descheduled its thread.
    assert report["cycles"] + report["overruns"] == CYCLES, report
    assert report["stopped"] is None
    assert report["refused"] == 0
    assert report["answered"] >= 1000
    assert all(abs(r * 1e3 - l) < 1e-6 for r, l in zip(report["position"], last)), (report, last)
