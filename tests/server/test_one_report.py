"""One dance job: `coactive dance` and the service (through the batch client) write the same report."""

import json
import os
import subprocess
import sys

import pytest

from client_plugin.batch import Client, dance_song, ensure_vocabulary
from service.pipeline import DanceReport

# what differs by design: how long each stage took, the files each wrote, and the service's ids for the
# choreography it stored (the CLI stores none)
PER_RUN = ("timings", "outputs", "choreography_id", "version")


@pytest.mark.slow
def test_the_cli_and_the_service_report_the_same_dance(tmp_path, local_server, small_server_args, write_song):
    home, clips, local = tmp_path / "home", tmp_path / "clips", tmp_path / "cli"
    for folder in (home, clips, local):
        folder.mkdir()
    song = write_song(tmp_path / "song.wav")
    server = local_server(home, *small_server_args)
    try:
        client = Client(server.channel(), retries=0)
        ensure_vocabulary(client, "salamander")
        dance_song(client, song, "salamander", clips)
        client.channel.close()
    finally:
        server.stop()
    # the CLI with the server's small budgets, on the same artifact cache
    run = subprocess.run([sys.executable, "-m", "service.cli", "dance", str(song), "--character", "salamander",
                          "--babble-episodes", "6", "--moves", "2", "--workers", "1", "-q",
                          "-o", str(local / "song.usda")],
                         capture_output=True, text=True, timeout=600, env=dict(os.environ, COACTIVE_HOME=str(home)))
    assert run.returncode == 0, run.stderr
    served = json.loads((clips / "song.json").read_text())
    made = json.loads((local / "song.json").read_text())
    assert set(served) == set(made) == set(DanceReport.__dataclass_fields__)
    assert served["choreography_id"] and served["version"] == 1 and made["choreography_id"] is None
    assert served["timings"] and made["timings"]
    for key in PER_RUN:
        served.pop(key), made.pop(key)
    assert served == made
    assert made["song"] == "song.wav" and len(made["eight_counts"]) >= 4 and made["artifacts_cached"] is True
