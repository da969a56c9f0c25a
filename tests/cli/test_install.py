"""A non-editable install works away from the checkout: the code and its data (policies, characters) ship."""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import soundfile as sf

from service.music.songgen import SongSpec, synthesize

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_a_wheel_install_dances_with_its_committed_policy_and_beat_model(tmp_path):
    fresh = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(fresh)], check=True, timeout=120)
    python = fresh / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies come from this environment (a path in a .pth file, whose own .pth files, the editable
    # install of this checkout among them, are not run); the project itself is copied in, not linked
    paths = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "deps.pth").write_text("\n".join(sorted(paths)) + "\n")
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps",
                              "--no-build-isolation", "--quiet", str(ROOT)],
                             capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert install.returncode == 0, install.stderr
    assert (site / "policies" / "salamander.pt").is_file() and (site / "characters" / "salamander.json").is_file()
    assert (site / "service" / "music" / "beat_model.npz").is_file()
    assert (site / "policies" / "gaits" / "snake-1mps-top4.pt").is_file()  # the committed gaits ship too

    song = tmp_path / "song.wav"
    sample = synthesize(SongSpec(bpm=120.0, duration=12), seed=0)
    sf.write(song, sample.y, sample.sr)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["COACTIVE_HOME"] = str(tmp_path / "home")
    run = subprocess.run([str(fresh / "bin" / "coactive"), "dance", str(song), "--controller", "policy",
                          "--babble-episodes", "4", "--moves", "2", "--workers", "1", "-q", "-o", "out.usda"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "out.json").read_text())
    assert report["controller"].startswith(f"policy {site / 'policies' / 'salamander.pt'}"), report["controller"]
    assert report["policy"]["vocabulary"] and not report["fell"]
    assert report["beat_source"] == "learned tracker"  # the beat model shipped as package data
    where = subprocess.run([str(python), "-c", "import service; print(service.__file__)"], capture_output=True,
                           text=True, check=True, cwd=tmp_path, env=env).stdout.strip()
    assert Path(where).is_relative_to(site)
