"""Build the Blender extension's installable zips: `coactive addon` (make addon).

The extension is this folder's add-on files (the manifest, __init__.py, core/ and blender/)
staged with the wheels the core needs (grpcio, protobuf and grpcio-health-checking, at the
versions of this environment, against which core/api/ is generated), then built and
validated with the extension CLI that the `bpy` wheel ships, one zip per platform the
manifest declares. The wheels come from the package registry once, into a cache folder.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ADDON_FILES = ("blender_manifest.toml", "__init__.py", "core", "blender")
PACKAGES = ("grpcio", "protobuf", "grpcio-health-checking")
# pip's --platform per platform of the manifest; the universal2 macOS wheel serves both Macs
PIP_PLATFORMS = {
    "linux-x64": "manylinux_2_17_x86_64",
    "macos-arm64": "macosx_11_0_universal2",
    "macos-x64": "macosx_11_0_universal2",
    "windows-x64": "win_amd64",
}
PYTHON = "3.11"  # Blender 4.2 to 5.x embed Python 3.11
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "coactive" / "addon-wheels"


class BuildError(RuntimeError):
    """The extension cannot be built here; the message says what is missing."""


@dataclass(frozen=True)
class Built:
    """One installable zip and the platform it is for."""

    platform: str
    path: Path


def manifest() -> dict:
    return tomllib.loads((HERE / "blender_manifest.toml").read_text())


def extension_cli() -> Path:
    """blender_ext.py from the installed `bpy` wheel (bpy/VERSION/scripts/addons_core/bl_pkg/cli/)."""
    try:
        spec = metadata.distribution("bpy")
    except metadata.PackageNotFoundError:
        raise BuildError("building the add-on needs Blender's extension CLI from the bpy wheel: "
                         "pip install 'bpy==4.5.*' (Python 3.11, x86_64), or make test's set-up") from None
    found = sorted(Path(spec.locate_file("bpy")).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"the bpy wheel {spec.version} holds no scripts/addons_core/bl_pkg/cli/blender_ext.py")
    return found[-1]


def pinned() -> list[str]:
    """`name==version` of each wheel the core needs, as installed here."""
    try:
        return [f"{name}=={metadata.version(name)}" for name in PACKAGES]
    except metadata.PackageNotFoundError as e:
        raise BuildError(f"{e.name} is not installed here; install coactive first (pip install -e .)") from None


def wheels(platforms: list[str], cache: Path = CACHE) -> list[Path]:
    """The wheels for `platforms`, downloaded once into `cache` (pip download, binary only)."""
    out: list[Path] = []
    for pip_platform in dict.fromkeys(PIP_PLATFORMS[p] for p in platforms):
        folder = cache / pip_platform
        for requirement in pinned():
            name, version = requirement.split("==")
            stem = re.sub(r"[-.]", "_", name).lower() + "-" + version + "-"
            have = [w for w in folder.glob("*.whl") if w.name.lower().startswith(stem)]
            if not have:
                folder.mkdir(parents=True, exist_ok=True)
                done = subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps",
                                       "--only-binary=:all:", "--python-version", PYTHON, "--platform", pip_platform,
                                       "--dest", str(folder), requirement], capture_output=True, text=True)
                have = [w for w in folder.glob("*.whl") if w.name.lower().startswith(stem)]
                if done.returncode != 0 or not have:
                    raise BuildError(f"could not download {requirement} for {pip_platform}: "
                                     f"{done.stderr.strip()[-500:]}")
            out += have
    return list({w.name: w for w in out}.values())  # a pure-Python wheel once, whichever platform fetched it


def stage(folder: Path, wheel_files: list[Path]) -> Path:
    """The extension's source folder: the add-on files, the wheels in wheels/, the manifest naming them."""
    for name in ADDON_FILES:
        source = HERE / name
        if source.is_dir():
            shutil.copytree(source, folder / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(source, folder / name)
    (folder / "wheels").mkdir()
    for wheel in wheel_files:
        shutil.copy2(wheel, folder / "wheels" / wheel.name)
    listed = ",\n".join(f'  "./wheels/{w.name}"' for w in sorted(wheel_files))
    text = (folder / "blender_manifest.toml").read_text()
    text, n = re.subn(r"^wheels = \[\]$", f"wheels = [\n{listed},\n]", text, flags=re.MULTILINE)
    if n != 1:
        raise BuildError("blender_manifest.toml must hold the line `wheels = []` for the build to fill")
    (folder / "blender_manifest.toml").write_text(text)
    return folder


def _cli(*args: str) -> dict:
    done = subprocess.run([sys.executable, str(extension_cli()), *args, "--output-type", "JSON"],
                          capture_output=True, text=True)
    messages = [json.loads(line) for line in done.stdout.splitlines() if line.strip().startswith("[")]
    errors = [m[1] for m in messages if m[0] in ("ERROR", "FATAL_ERROR")]
    if done.returncode != 0 or errors:
        raise BuildError(f"blender_ext {args[0]} failed: {'; '.join(map(str, errors)) or done.stderr.strip()[-800:]}")
    return {"messages": messages}


def build(output: Path, cache: Path = CACHE) -> list[Built]:
    """Build and validate one zip per platform the manifest declares into `output` (made if missing).

    Parameters
    ----------
    output : path
        The folder the zips go to, named as Blender names split builds: `coactive-VERSION-PLATFORM.zip`.
    cache : path
        Where downloaded wheels are kept between builds.

    Returns
    -------
    list of Built
        The zips, each holding only the wheels of its platform and validated by `blender_ext validate`.
    """
    plan = manifest()
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="coactive-addon-") as tmp:
        source = Path(tmp) / plan["id"]
        source.mkdir()
        stage(source, wheels(plan["platforms"], cache))
        _cli("build", "--source-dir", str(source), "--output-dir", str(output), "--split-platforms",
             "--valid-tags", "")
    built = []
    for platform in plan["platforms"]:
        zip_path = output / f"{plan['id']}-{plan['version']}-{platform.replace('-', '_')}.zip"
        if not zip_path.is_file():
            raise BuildError(f"blender_ext build made no {zip_path.name} in {output}")
        _cli("validate", str(zip_path))
        built.append(Built(platform, zip_path))
    return built
