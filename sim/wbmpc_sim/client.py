"""A Python client for the server (used by the tests; the engine has its own in Rust)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from .protocol import Channel

SIM_DIR = Path(__file__).resolve().parent.parent


class SimError(Exception):
    pass


class Client:
    def __init__(self, robot: str | Path, world: str | Path, env: dict | None = None, extra_args=()):
        full_env = dict(os.environ)
        full_env["PYTHONPATH"] = str(SIM_DIR) + os.pathsep + full_env.get("PYTHONPATH", "")
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "wbmpc_sim.server", "--robot", str(robot), "--world", str(world), *extra_args],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=full_env)
        self.ch = Channel(self.proc.stdout.fileno(), self.proc.stdin.fileno())
        self.hello = self.ch.recv()
        if self.hello is None or self.hello.get("type") != "hello":
            err = self.proc.stderr.read().decode(errors="replace") if self.hello is None else self.hello
            self.close()
            raise SimError(f"no hello from the server: {err}")

    def request(self, msg: dict, allow_nan: bool = False) -> dict:
        self.ch.send(msg, allow_nan=allow_nan)
        reply = self.ch.recv()
        if reply is None:
            raise SimError("server closed the channel")
        return reply

    def call(self, msg: dict) -> dict:
        reply = self.request(msg)
        if reply.get("type") == "error":
            raise SimError(reply["message"])
        return reply

    def reset(self, x, world_joints=None):
        return self.call({"op": "reset", "x": list(x), "world_joints": world_joints or {}})

    def step(self, u, x_ref, gripper="hold", dt=0.01):
        return self.call({"op": "step", "u": list(u), "x_ref": list(x_ref), "gripper": gripper, "dt": dt})

    def close(self):
        if self.proc.poll() is None:
            try:
                self.ch.send({"op": "close"})
                self.ch.recv()
            except OSError:
                pass
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.stderr_text = self.proc.stderr.read().decode(errors="replace")
        self.proc.stderr.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
