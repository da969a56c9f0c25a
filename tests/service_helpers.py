"""A real `coactive serve` process on loopback for the service tests, and small songs."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import grpc
import soundfile as sf
from grpc_health.v1 import health_pb2, health_pb2_grpc

from service.songgen import SongSpec, synthesize

SMALL = ["--babble-episodes", "6", "--moves", "2"]


def write_song(path: Path, bpm: float = 120.0, seed: int = 0) -> Path:
    s = synthesize(SongSpec(bpm=bpm, duration=12), seed=seed)
    sf.write(path, s.y, s.sr)
    return path


class Server:
    """`python -m service.cli serve --port 0 ...` in a subprocess, up once its health is SERVING."""

    def __init__(self, home: Path, *args: str, ca: Path | None = None):
        self.home, self.args, self.ca = home, args, ca
        self.proc = None
        self.start()

    def start(self) -> None:
        env = dict(os.environ, COACTIVE_HOME=str(self.home), PYTHONUNBUFFERED="1")
        with open(self.home / "server.log", "a") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", "0", *self.args],
                                         stdout=subprocess.PIPE, stderr=log, text=True, env=env)
        line = self.proc.stdout.readline()
        match = re.search(r"serving on [\d.]+:(\d+)", line)
        assert match, f"server did not start: {line!r}\n{(self.home / 'server.log').read_text()[-3000:]}"
        self.port = int(match.group(1))
        self.address = f"{'localhost' if self.ca else '127.0.0.1'}:{self.port}"
        with self.channel() as channel:
            health = health_pb2_grpc.HealthStub(channel)
            deadline = time.monotonic() + 60
            while True:
                try:
                    if health.Check(health_pb2.HealthCheckRequest(), timeout=5).status == health_pb2.HealthCheckResponse.SERVING:
                        break
                except grpc.RpcError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)

    def channel(self) -> grpc.Channel:
        if self.ca:
            return grpc.secure_channel(self.address, grpc.ssl_channel_credentials(self.ca.read_bytes()))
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
