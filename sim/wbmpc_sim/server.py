"""The simulator server: `python -m wbmpc_sim.server --robot ROBOT.toml --world WORLD.toml [--gui] [--realtime]`.

The protocol runs over the process's original stdin/stdout, which are moved to private descriptors before anything
else; fd 1 then points at stderr, so whatever Bullet's C++ layer prints cannot corrupt a frame. The first frame is a
hello (or an error with a reason), then one reply per request:
  {"op": "reset", "x": [...], "world_joints": {"door/hinge": 0.0}}          -> state
  {"op": "step", "u": [...], "x_ref": [...], "gripper": "hold", "dt": 0.01}  -> state
  {"op": "force", "link": "panda_hand", "force_n": [fx, fy, fz], "duration_s": 0.5} -> ok
  {"op": "frames"} -> frames ; {"op": "aabbs"} -> obstacle bounding boxes ; {"op": "camera", "width": 320, "height": 240} -> camera ; {"op": "close"} -> bye
A refused request gets {"type": "error", "message": ...} and leaves the simulation untouched.
WBMPC_SIM_FAULT=hang-on-start|die-on-start|hang-on-step|die-on-step injects faults (for the host's watchdog tests).
"""
from __future__ import annotations

import os
import sys


def _protect_stdout() -> tuple[int, int]:
    proto_in = os.dup(0)
    proto_out = os.dup(1)
    os.dup2(2, 1)  # Bullet prints to fd 1: send it to stderr
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.close(devnull)
    sys.stdout = sys.stderr
    return proto_in, proto_out


def main(argv=None) -> int:
    proto_in, proto_out = _protect_stdout()
    import argparse
    import time

    from .config import ConfigError, load_robot, load_world
    from .protocol import PROTOCOL_VERSION, Channel, ProtocolError

    ap = argparse.ArgumentParser(prog="wbmpc_sim.server")
    ap.add_argument("--robot", required=True)
    ap.add_argument("--world", required=True)
    ap.add_argument("--gui", action="store_true")
    ap.add_argument("--realtime", action="store_true")
    # the engine passes its own (JOINT_LIMIT_TOLERANCE_RAD): states it accepts, references it may send
    ap.add_argument("--limit-tolerance-rad", type=float, default=None)
    args = ap.parse_args(argv)
    ch = Channel(proto_in, proto_out)
    fault = os.environ.get("WBMPC_SIM_FAULT", "")

    def fail(kind: str, message: str) -> int:
        print(f"wbmpc_sim.server: {message}", file=sys.stderr)
        try:
            ch.send({"type": "error", "kind": kind, "message": message})
        except OSError:
            pass
        return 2

    if fault == "hang-on-start":
        time.sleep(3600)
    if fault == "die-on-start":
        print("wbmpc_sim.server: injected fault die-on-start", file=sys.stderr)
        os._exit(3)
    try:
        robot = load_robot(args.robot)
        world = load_world(args.world)
    except ConfigError as e:
        return fail("config", str(e))
    if args.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        # Bullet's GUI exits the process from C++ when there is no X server: say why first
        return fail("config", "--gui needs a display but DISPLAY is not set; fix: run without --gui or under xvfb-run")
    try:
        import pybullet  # noqa: F401
    except ImportError as e:
        return fail("pybullet_missing", f"pybullet is not installed for {sys.executable} ({e})")
    from .physics import CommandError, Sim

    try:
        sim = Sim(robot, world, gui=args.gui, realtime=args.realtime,
                  limit_tolerance_rad=args.limit_tolerance_rad)
    except (ValueError, OSError) as e:
        return fail("config", str(e))
    hello = sim.handshake()
    hello["protocol"] = PROTOCOL_VERSION
    ch.send(hello)
    while True:
        try:
            msg = ch.recv()
        except ProtocolError as e:
            return fail("protocol", str(e))
        if msg is None:
            break
        op = msg.get("op")
        try:
            if op == "step":
                if fault == "hang-on-step":
                    time.sleep(3600)
                if fault == "die-on-step":
                    print("wbmpc_sim.server: injected fault die-on-step", file=sys.stderr, flush=True)
                    os._exit(3)
                reply = sim.step(msg.get("u"), msg.get("x_ref"), msg.get("gripper", "hold"), msg.get("dt", 0.01))
            elif op == "reset":
                reply = sim.reset(msg.get("x"), msg.get("world_joints"))
            elif op == "force":
                sim.apply_force(msg.get("link"), msg.get("force_n"), msg.get("duration_s"))
                reply = {"type": "ok", "applied": True}
            elif op == "frames":
                reply = {"type": "frames", "t": sim.t, "frames": sim.frames()}
            elif op == "camera":
                reply = sim.camera(msg.get("width", 320), msg.get("height", 240), msg.get("eye"), msg.get("target"),
                                   msg.get("fov_deg", 60.0))
            elif op == "aabbs":
                reply = {"type": "aabbs", "aabbs": sim.aabbs()}
            elif op == "ping":
                reply = {"type": "pong"}
            elif op == "close":
                ch.send({"type": "bye"})
                break
            else:
                raise CommandError(f"unknown op {op!r}")
        except CommandError as e:
            reply = {"type": "error", "kind": "command", "message": str(e)}
        try:
            ch.send(reply)
        except ValueError:
            # a NaN in the reply: the physics blew up; say so instead of sending a poisoned state
            ch.send({"type": "error", "kind": "physics", "message": f"the simulation state is not finite after op {op!r}"})
    sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
