"""Start a real `coactive serve` process on a free loopback port and wait until its health says SERVING.

For whoever needs a live server on this machine without a fixed port: the tests, the
benchmarks, a script. The process writes its store under the given COACTIVE_HOME and
its log to HOME/server.log.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

HEALTH_WAIT = 60.0  # seconds a fresh server may take to answer its first health check


class LocalServer:
    """`python -m service.cli serve --port 0 ARGS` in a subprocess, up once its health is SERVING."""

    def __init__(self, home: Path, *args: str, ca: Path | None = None):
        self.home, self.args, self.ca = Path(home), args, ca
        self.proc = None
        self.start()

    def start(self) -> None:
        env = dict(os.environ, COACTIVE_HOME=str(self.home), PYTHONUNBUFFERED="1")
        with open(self.home / "server.log", "a") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", "0", *self.args],
                                         stdout=subprocess.PIPE, stderr=log, text=True, env=env)
        line = self.proc.stdout.readline()
        match = re.search(r"serving on [\d.]+:(\d+)", line)
        if not match:
            self.proc.wait(30)
            raise RuntimeError(f"the server did not start: {line!r}\n{(self.home / 'server.log').read_text()[-3000:]}")
        self.port = int(match.group(1))
        self.address = f"{'localhost' if self.ca else '127.0.0.1'}:{self.port}"
        self.wait_healthy()

    def wait_healthy(self, seconds: float = HEALTH_WAIT) -> None:
        with self.channel() as channel:
            health = health_pb2_grpc.HealthStub(channel)
            deadline = time.monotonic() + seconds
            while True:
                try:
                    if health.Check(health_pb2.HealthCheckRequest(), timeout=5).status == health_pb2.HealthCheckResponse.SERVING:
                        return
                except grpc.RpcError:
                    if time.monotonic() > deadline:
                        raise
                time.sleep(0.1)

    def channel(self) -> grpc.Channel:
        if self.ca:
            return grpc.secure_channel(self.address, grpc.ssl_channel_credentials(Path(self.ca).read_bytes()))
        return grpc.insecure_channel(self.address)

    def kill(self) -> None:
        """kill -9: no shutdown code runs."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(30)
        self.proc.stdout.close()

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(30)
            self.proc.stdout.close()
