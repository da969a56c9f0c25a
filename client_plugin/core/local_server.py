"""A `coactive serve` started by the client on a free loopback port, stopped with the client.

For an animator with Coactive installed on the same machine: no server to run by hand. The
process writes its store under its COACTIVE_HOME and its log to HOME/server.log.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
from pathlib import Path

from .connection import CoactiveError

START_WAIT = 120.0  # seconds the server may take to print where it listens


class LocalServer:
    """`COMMAND serve --host 127.0.0.1 --port 0` in a subprocess; `address` once it listens."""

    def __init__(self, command: str, home: str | Path, *args: str):
        self.command, self.home, self.args = command, Path(home), args
        self.proc: subprocess.Popen | None = None
        self.address = ""

    def start(self) -> str:
        """Start the server and return its address; CoactiveError naming the cause when it does not start."""
        if self.running:
            return self.address
        self.home.mkdir(parents=True, exist_ok=True)
        argv = [*shlex.split(self.command), "serve", "--host", "127.0.0.1", "--port", "0", *self.args]
        env = dict(os.environ, COACTIVE_HOME=str(self.home), PYTHONUNBUFFERED="1")
        log = open(self.home / "server.log", "a")
        try:
            self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=log, text=True, env=env)
        except OSError as e:
            raise CoactiveError(f"cannot start {argv[0]!r}: {e.strerror}; set the path of the coactive command "
                                "in the add-on's preferences", "FAILED_PRECONDITION") from None
        finally:
            log.close()
        line = self.proc.stdout.readline()
        match = re.search(r"serving on [\d.]+:(\d+)", line)
        if not match:
            self.stop()
            tail = (self.home / "server.log").read_text(errors="replace")[-1500:]
            raise CoactiveError(f"the local server did not start: {line.strip() or 'no output'}\n{tail}",
                                "FAILED_PRECONDITION")
        self.address = f"127.0.0.1:{match.group(1)}"
        return self.address

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after 20 s)."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(20)
        if self.proc.stdout:
            self.proc.stdout.close()
        self.proc, self.address = None, ""
