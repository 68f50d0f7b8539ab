"""The MAVLink bridge to ArduSub against an emulator (tests/ardusub_emulator.py) over UDP on 127.0.0.1:
ArduSub's command path in NumPy, flights to a goal 2 m away in both modes, neutral on stale state,
malformed and foreign messages, the command line."""

import signal
import logging
import socket
import subprocess
import sys
import threading
import time
from importlib.resources import files

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from ardusub_emulator import Emulator  # noqa: E402

from warp_mppi import frames, load  # noqa: E402
from warp_mppi.control import MPPIConfig  # noqa: E402
from warp_mppi.mavlink import ardusub  # noqa: E402
from warp_mppi.mavlink.bridge import Bridge, BridgeConfig, controller_limits, mavutil  # noqa: E402

GOAL_NED = (2.0, 0.0, 1.0, 0.0)  # 2 m north of the start (0, 0, 1), facing north
GOAL_ENU = np.array([0.0, 2.0, -1.0])
MPPI = MPPIConfig(samples=256, horizon=25)  # the vehicle file's noise (0.1)
HEAVY = load("bluerov2-heavy")


def _port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _bridge(port, mppi=MPPI, goal_ned=GOAL_NED, **kw) -> Bridge:
    cfg = BridgeConfig(connect=f"udpin:127.0.0.1:{port}", connect_timeout=5.0, **kw)
    return Bridge(cfg, HEAVY, load("bluerov2-heavy", variant="controller"), goal_ned=goal_ned, mppi=mppi)


def _fly_to_goal(em: Emulator, timeout: float = 20.0) -> float:
    """Seconds until the plant is within 0.1 m of the goal and slower than 5 cm/s (fails after timeout)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        x = em.state_enu
        if np.linalg.norm(x[:3] - GOAL_ENU) < 0.1 and np.linalg.norm(x[7:10]) < 0.05:
            return time.monotonic() - t0
        time.sleep(0.2)
    pytest.fail(f"not within 0.1 m of the goal after {timeout} s: at {em.state_enu[:3].round(3).tolist()}")


def _commands(em: Emulator, kind: str):
    return [(t, f) for t, k, f in em.received if k == kind]


# -- ArduSub's command path ------------------------------------------------------------------------------


def test_manual_control_scaling_follows_joystick_cpp():
    cal = ardusub.Calibration()  # gain 0.5, JS_THR_GAIN 1
    rc = ardusub.manual_to_rc(1000, -1000, 1000, 500, cal)
    assert rc == {"pitch": 1500, "roll": 1500, "throttle": 1700, "yaw": 1600, "forward": 1700, "lateral": 1300}
    assert ardusub.manual_to_rc(0, 0, 500, 0, cal)["throttle"] == 1500
    assert ardusub.manual_to_rc(0, 0, 0, 0, ardusub.Calibration(gain=1.0))["throttle"] == 1100
    full = ardusub.manual_to_rc(1000, 1000, 1000, 1000, ardusub.Calibration(gain=1.0, throttle_gain=2.0))
    assert full["throttle"] == 1900 and full["forward"] == 1900  # constrained to 1100..1900
    np.testing.assert_array_equal(ardusub.manual_control_to_pwm(0, 0, 500, 0, cal), [1500] * 8)


def test_vectored_6dof_mix_normalises_each_group():
    cal = ardusub.Calibration()
    out = ardusub.mix([0, 0, 0, 0, 1.0, 0], cal)  # full forward: horizontals only
    np.testing.assert_allclose(out, [-1, -1, 1, 1, 0, 0, 0, 0])
    out = ardusub.mix([0, 0, 1.0, 0, 1.0, 1.0], cal)  # yaw + forward + lateral: divided by the largest sum (3)
    np.testing.assert_allclose(out[:4], np.array([1 - 1 + 1, -1 - 1 - 1, -1 + 1 + 1, 1 + 1 - 1]) / 3.0)
    out = ardusub.mix([0, 0, 0, 0.5, 0, 0], cal)  # throttle up: verticals reverse (they push down)
    np.testing.assert_allclose(out, [0, 0, 0, 0, -0.5, -0.5, -0.5, -0.5])
    # the factors push the BlueROV2 Heavy the way ArduSub's axes say (FRD forward, right, down, yaw right)
    b_frd = np.diag([1, -1, -1, 1, -1, -1]) @ HEAVY.thrusters.allocation_matrix
    f = ardusub.VECTORED_6DOF
    for col, row in ((4, 0), (5, 1), (2, 5)):
        w = b_frd @ f[:, col]
        assert w[row] > 0 and np.allclose(np.delete(w, [row, 3, 4]), 0, atol=1e-9)  # roll/pitch: the 8.5 cm offset
    assert (b_frd @ f[:, 3])[2] < 0  # throttle factor -1 on motors pushing down: positive throttle is up


def test_t200_curve_round_trip_and_range():
    f = np.linspace(-39.9, 60.0, 201)
    np.testing.assert_allclose(ardusub.pwm_to_thrust(ardusub.thrust_to_pwm(f)), f, atol=2e-3)
    assert ardusub.thrust_to_pwm(0.0) == pytest.approx(1498.0)
    pwm = ardusub.thruster_pwm([-1e3, 0.0, 1e3, np.float64(51.0)], HEAVY.thrusters.min_thrust[:4],
                               HEAVY.thrusters.max_thrust[:4])  # fmt: skip
    assert pwm.tolist()[1] == 1498 and all(1100 <= p <= 1900 for p in pwm)


def test_wrench_to_manual_control_inverts_the_emulated_path():
    thr = HEAVY.thrusters
    cal = ardusub.Calibration()
    mapper = ardusub.ManualMapper(thr.allocation_matrix, cal, thr.min_thrust, thr.max_thrust)
    lim = controller_limits(mapper)
    assert 40 < lim[0] < 60 and 40 < lim[2] < 80 and lim[3] == lim[4] == 1e-6
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.uniform(-0.6, 0.6, size=6) * lim
        mc = mapper.manual_control(w)
        got = thr.allocation_matrix @ np.clip(ardusub.pwm_to_thrust(ardusub.manual_control_to_pwm(*mc, cal)),
                                              thr.min_thrust, thr.max_thrust)  # fmt: skip
        # surge, sway, heave and yaw within the resolution of the integer sticks and PWM; roll and
        # pitch are not commanded
        np.testing.assert_allclose(got[[0, 1, 2, 5]], w[[0, 1, 2, 5]], atol=1.2)
    x, y, z, r = mapper.manual_control(np.full(6, 1e6))
    assert (x, y, r) == (1000, -1000, -1000) and z == 1000


# -- flights against the emulator ------------------------------------------------------------------------


def test_manual_mode_flies_to_the_goal_and_goes_neutral_on_stale_state(caplog):
    caplog.set_level(logging.INFO, logger="warp_mppi.mavlink")
    port = _port()
    em = Emulator(port, armed=False, mode=0)  # disarmed, in STABILIZE
    em.start()
    bridge = _bridge(port, arm=True)
    stop = threading.Event()
    try:
        bridge.connect()
        run = threading.Thread(target=bridge.run, args=(stop,))
        run.start()
        time.sleep(1.5)
        # not MANUAL: only neutral, and no arming
        early = _commands(em, "MANUAL_CONTROL")
        assert early and all((f["x"], f["y"], f["z"], f["r"]) == (0, 0, 500, 0) for _, f in early)
        assert not em.armed and not _commands(em, "COMMAND_LONG")
        em.mode = 19
        # malformed bytes, a frame with a bad checksum and a foreign system's wild state and mode
        def garbage(conn):
            foreign = mavutil.mavlink.MAVLink(conn, srcSystem=2, srcComponent=1)
            foreign.heartbeat_send(12, 3, 0, 0, 4)
            foreign.attitude_send(0, float("nan"), 3.0, 1.0, 0, 0, 0)
            foreign.local_position_ned_send(0, 1e9, 0, 0, 0, 0, 0)
            conn.write(bytes(np.random.default_rng(0).integers(0, 256, 64, dtype=np.uint8)))
            conn.write(b"\xfd\x09\x00\x00\x00\x01\x01\x1e\x00\x00" + bytes(20))  # bad checksum

        em.inject(garbage)
        em.inject(lambda conn: conn.mav.statustext_send(mavutil.mavlink.MAV_SEVERITY_WARNING, b"Leak Detected"))
        took = _fly_to_goal(em)
        assert em.armed and bridge.stats["foreign"] >= 3 and bridge.stats["bad"] + bridge.stats["foreign"] >= 4
        # the state stops: neutral within 0.5 s (stale_after 0.4 s, the link watched every 20 ms between
        # commands), then commands again when it resumes
        em.sending_state = False
        stopped = time.monotonic()
        time.sleep(1.2)
        after = [(t, f) for t, f in _commands(em, "MANUAL_CONTROL") if t > stopped]
        neutral = [t for t, f in after if (f["x"], f["y"], f["z"], f["r"]) == (0, 0, 500, 0)]
        assert neutral, "no neutral command after the state stopped"
        latency = neutral[0] - stopped
        assert 0.3 < latency <= 0.5  # as the emulator received it, at its 20 Hz tick
        em.sending_state = True
        resumed = time.monotonic()
        time.sleep(1.5)
        again = [f for t, f in _commands(em, "MANUAL_CONTROL") if t > resumed + 0.3]
        assert again and any((f["x"], f["y"], f["z"], f["r"]) != (0, 0, 500, 0) for f in again)
        # the vehicle's own system sends a non-finite attitude, then a position out of range: neutral while
        # it lasts, commands again after
        for bad in ("attitude", "position"):
            em.sending_state = False
            time.sleep(0.15)

            def wild(conn, bad=bad):
                conn.mav.attitude_send(0, float("nan") if bad == "attitude" else 0.0, 0.0, 0.0, 0, 0, 0)
                conn.mav.local_position_ned_send(0, 2e5 if bad == "position" else 0.0, 0.0, 1.0, 0, 0, 0)

            sent = time.monotonic()
            for _ in range(6):
                em.inject(wild)
                time.sleep(0.05)
            wild_commands = [f for t, f in _commands(em, "MANUAL_CONTROL") if t > sent + 0.15]
            assert wild_commands and all((f["x"], f["y"], f["z"], f["r"]) == (0, 0, 500, 0) for f in wild_commands)
            em.sending_state = True
            back = time.monotonic()
            time.sleep(1.0)
            assert any((f["x"], f["y"], f["z"], f["r"]) != (0, 0, 500, 0)
                       for t, f in _commands(em, "MANUAL_CONTROL") if t > back + 0.3), bad  # fmt: skip
        print(f"manual: within 0.1 m after {took:.1f} s; neutral {latency * 1e3:.0f} ms after the state stopped")
    finally:
        stop.set()
        run.join(10)
        bridge.close()
        time.sleep(0.3)
        em.stop()
    assert not em.armed  # the bridge armed it, so it disarmed on exit
    fields = _commands(em, "MANUAL_CONTROL")
    assert all(isinstance(f[k], int) and -1000 <= f[k] <= 1000 for _, f in fields for k in ("x", "y", "r"))
    assert all(isinstance(f["z"], int) and 0 <= f["z"] <= 1000 and f["target"] == 1 for _, f in fields)
    assert fields[-1][1]["z"] == 500 and fields[-1][1]["x"] == 0  # neutral last
    beats = [t for t, _ in _commands(em, "HEARTBEAT")]
    gaps = np.diff(beats)
    assert len(beats) >= 5 and np.all(gaps > 0.8) and np.all(gaps < 1.3)  # 1 Hz as a ground station
    assert em.refused == 0
    log = caplog.text
    assert "Leak Detected" in log and "vehicle mode STABILIZE -> MANUAL" in log and "vehicle armed" in log
    assert log.count("vehicle in STABILIZE mode, not MANUAL") == 1  # said once, not every period


def test_thrusters_mode_flies_to_the_goal_at_20_hz_without_arming():
    port = _port()
    em = Emulator(port, armed=False, passthrough=True, streams=("ODOMETRY",))  # the state from ODOMETRY alone
    em.start()
    bridge = _bridge(port, MPPI.replace(horizon=40), mode="thrusters", passthrough=True, rate=20.0)  # 2 s ahead
    stop = threading.Event()
    try:
        bridge.connect()
        run = threading.Thread(target=bridge.run, args=(stop,))
        run.start()
        took = _fly_to_goal(em)
        print(f"thrusters: within 0.1 m after {took:.1f} s")
    finally:
        stop.set()
        run.join(10)
        bridge.close()
        time.sleep(0.2)
        em.stop()
    overrides = _commands(em, "RC_CHANNELS_OVERRIDE")
    assert len(overrides) > 40 and not _commands(em, "MANUAL_CONTROL") and not _commands(em, "COMMAND_LONG")
    for _, f in overrides:
        assert all(1100 <= f[f"chan{i}_raw"] <= 1900 for i in range(1, 9))
        assert all(f[f"chan{i}_raw"] in (0, 65535) for i in range(9, 19))
    assert [overrides[-1][1][f"chan{i}_raw"] for i in range(1, 9)] == [1500] * 8
    assert not em.armed


def test_depth_only_holds_depth_and_heading_and_leaves_x_y_alone():
    port = _port()
    em = Emulator(port, streams=("ATTITUDE", "VFR_HUD"))  # no horizontal position source
    em.start()
    bridge = _bridge(port, goal_ned=(5.0, 5.0, 1.5, 30.0), depth_only=True)  # N, E ignored
    stop = threading.Event()
    try:
        bridge.connect()
        run = threading.Thread(target=bridge.run, args=(stop,))
        run.start()
        t0, ok = time.monotonic(), False
        while time.monotonic() - t0 < 25 and not ok:
            time.sleep(0.2)
            x = em.state_enu
            yaw_ned = np.degrees(frames.yaw_ned_to_enu(2 * np.arctan2(x[5], x[6])))
            ok = abs(x[2] + 1.5) < 0.1 and abs(yaw_ned - 30.0) < 5.0 and np.linalg.norm(x[7:10]) < 0.05
        took = time.monotonic() - t0
    finally:
        stop.set()
        run.join(10)
        bridge.close()
        em.stop()
    assert ok, f"depth {-x[2]:.3f} m, heading {yaw_ned:.1f} deg after 25 s"
    sent = _commands(em, "MANUAL_CONTROL")
    assert sent and all(f["x"] == 0 and f["y"] == 0 for _, f in sent)
    assert np.linalg.norm(em.state_enu[:2]) < 0.5  # not flown towards N, E = 5, 5
    print(f"depth-only: 0.5 m down and 30 deg round within 0.1 m / 5 deg after {took:.1f} s")


def test_path_and_obstacles_files_are_read_in_ned(tmp_path):
    from warp_mppi.mavlink import cli

    (tmp_path / "p.yaml").write_text("path: {points: [[0, 0, 1], [4, 0, 1], [4, 3, 2]], speed: 0.3, heading: 90}\n")
    p = cli._ned_path(str(tmp_path / "p.yaml"))
    np.testing.assert_allclose(p.points, [[0, 0, -1], [0, 4, -1], [3, 4, -2]])
    assert p.heading == pytest.approx(0.0) and p.speed == 0.3  # east in NED is yaw 0 in ENU
    (tmp_path / "o.json").write_text('[{"type": "sphere", "center": [3, 1, 2], "radius": 0.5},'
                                     ' {"type": "cylinder", "p1": [0, 0, 0], "p2": [0, 0, 5], "radius": 0.2}]')
    s, c = cli._ned_obstacles(str(tmp_path / "o.json"))
    np.testing.assert_allclose(s.center, [1, 3, -2])
    np.testing.assert_allclose(c.p2, [0, 0, -5])
    (tmp_path / "bad.json").write_text('[{"type": "sphere", "center": [3, 1], "radius": 0.5}]')
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        cli._ned_obstacles(str(tmp_path / "bad.json"))


def test_the_bridge_takes_an_mppi_configuration_file(tmp_path):
    from warp_mppi.mavlink import cli

    f = tmp_path / "best.yaml"
    f.write_text("temperature: 0.05\nsamples: 300\nstate_weights: [1, 2, 3, 4, 0, 0, 0, 0, 0, 0]\n"
                 "terminal_weights: [7, 7, 7, 7, 0, 0, 0, 0, 0, 0]\ndt: 0.5\n")  # fmt: skip
    base = ["--connect", "udpin:127.0.0.1:1", "--goal-ned", "1", "0", "1", "0", "--samples", "64", "--horizon", "8"]
    cfg = cli.build(cli._parser().parse_args([*base, "--config", str(f)])).mppi_config
    assert (cfg.temperature, cfg.samples, cfg.dt) == (0.05, 64, 0.1)  # --samples and --rate win over the file
    assert cfg.state_weights == (1, 2, 3, 4, 0, 0, 0, 0, 0, 0) and cfg.terminal_weights == (7, 7, 7, 7, 0, 0, 0, 0, 0, 0)
    f.write_text("temperature: [1]\n")
    with pytest.raises(TypeError, match="best.yaml: key 'temperature'"):
        cli.build(cli._parser().parse_args([*base, "--config", str(f)]))


def test_calibration_comes_from_the_vehicle_file(tmp_path):
    cal = ardusub.Calibration.from_vehicle(HEAVY)
    assert (cal.gain, cal.throttle_gain, cal.yaw_scale) == (0.5, 1.0, 1.0)
    np.testing.assert_array_equal(cal.motor_factors, ardusub.VECTORED_6DOF)
    assert cal.curve.coeffs == ardusub.T200_PWM_COEFFS and cal.curve.thrust_range == ardusub.T200_FIT_RANGE
    assert ardusub.Calibration.from_vehicle(HEAVY, gain=0.8).gain == 0.8  # --pilot-gain overrides the file
    text = (files("warp_mppi.vehicles") / "data" / "bluerov2_heavy.yaml").read_text()
    for bad, key in (("pilot_gain: 0.5", "pilot_gain: 3"), ("motor_direction: [1, 1, 1, 1, 1, 1, 1, 1]",
                     "motor_direction: [1, 1, 1, 1, 1, 1, 1, 0]"), ("frame: vectored_6dof", "frame: vectored")):
        f = tmp_path / "v.yaml"
        f.write_text(text.replace(bad, key))
        with pytest.raises(ValueError, match=f"ardusub.{key.split(':')[0]}"):
            load(str(f))
    f.write_text(text.replace("thrust_to_pwm: [1498.0, 12.01, -0.04731, -0.002098, 2.251e-5]", "thrust_to_pwm: [1500, -1]"))
    with pytest.raises(ValueError, match="must rise"):
        ardusub.Calibration.from_vehicle(load(str(f)))


def test_bridge_refuses_bad_settings():
    with pytest.raises(ValueError, match="--passthrough"):
        BridgeConfig(connect="udpin:127.0.0.1:1", mode="thrusters")
    with pytest.raises(ValueError, match="rate"):
        BridgeConfig(connect="udpin:127.0.0.1:1", rate=500.0)
    with pytest.raises(ValueError, match="channels"):
        BridgeConfig(connect="udpin:127.0.0.1:1", channels=(1, 1, 2))
    with pytest.raises(ValueError, match="gain"):
        ardusub.Calibration(gain=2.0)


def test_pymavlink_is_imported_only_in_the_mavlink_package():
    import ast
    import pathlib

    import warp_mppi

    root = pathlib.Path(warp_mppi.__file__).parent
    for path in root.rglob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
        if "pymavlink" in names:
            assert path.relative_to(root).parts[0] == "mavlink", path
    code = "import sys, warp_mppi.experiments, warp_mppi.cli, warp_mppi.frames; print('pymavlink' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


# -- the command line ------------------------------------------------------------------------------------


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "warp_mppi.mavlink.cli", *args], capture_output=True, text=True,
                          timeout=120, **kw)  # fmt: skip


def test_cli_bad_arguments_and_unreachable_vehicle_exit_2():
    r = _cli("--connect", "udpin:127.0.0.1:9", "--goal-ned", "2", "0", "1", "0", "--mode", "thrusters")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("warp-mppi-mavlink: error:")
    assert "--passthrough" in r.stderr
    r = _cli("--connect", f"udpin:127.0.0.1:{_port()}", "--goal-ned", "2", "0", "1", "0", "--connect-timeout", "1")
    assert r.returncode == 2 and "no HEARTBEAT" in r.stderr.strip().splitlines()[-1]


def test_cli_sends_neutral_on_sigterm():
    port = _port()
    em = Emulator(port)
    em.start()
    try:
        proc = subprocess.Popen([sys.executable, "-m", "warp_mppi.mavlink.cli", "--connect", f"udpin:127.0.0.1:{port}",
                                 "--goal-ned", "2", "0", "1", "0", "--samples", "64", "--horizon", "10"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and not any(f["x"] != 0 for _, f in _commands(em, "MANUAL_CONTROL")):
            time.sleep(0.2)
        assert any(f["x"] != 0 for _, f in _commands(em, "MANUAL_CONTROL")), "the bridge never commanded"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        time.sleep(0.2)
    finally:
        em.stop()
    assert proc.returncode == 143, err
    last = _commands(em, "MANUAL_CONTROL")[-1][1]
    assert (last["x"], last["y"], last["z"], last["r"]) == (0, 0, 500, 0)
    assert "commanding (manual)" in err
