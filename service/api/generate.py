"""Regenerate both copies of the Python stubs from protos/ with grpc_tools.protoc.

protoc writes `from coactive.v1 import coactive_pb2`. The service's copy lives in the
package service.api, so that import becomes `from service.api import coactive_pb2`; the
Blender add-on's copy (client_plugin/core/api/) travels inside the extension, where no
`service` package exists, so its import is relative. tests/server/test_api_stubs.py fails
when either committed copy drifts from the proto.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROTO = "coactive/v1/coactive.proto"
FILES = ("coactive_pb2.py", "coactive_pb2.pyi", "coactive_pb2_grpc.py")
# Where each copy lives and how its grpc module imports the messages.
COPIES = {
    ROOT / "service" / "api": "from service.api import coactive_pb2",
    ROOT / "client_plugin" / "core" / "api": "from . import coactive_pb2",
}


def generate(out: Path, package_import: str = COPIES[ROOT / "service" / "api"]) -> list[Path]:
    """Write the stubs into folder `out`, importing the messages with `package_import`; returns their paths."""
    import grpc_tools
    from grpc_tools import protoc

    include = Path(grpc_tools.__file__).parent / "_proto"
    with tempfile.TemporaryDirectory() as tmp:
        code = protoc.main(["protoc", f"-I{ROOT / 'protos'}", f"-I{include}", f"--python_out={tmp}",
                            f"--pyi_out={tmp}", f"--grpc_python_out={tmp}", str(ROOT / "protos" / PROTO)])
        if code != 0:
            raise RuntimeError(f"protoc failed on {PROTO} (exit {code})")
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for name in FILES:
            text = (Path(tmp) / "coactive" / "v1" / name).read_text()
            text = text.replace("from coactive.v1 import coactive_pb2", package_import)
            (out / name).write_text(text)
            written.append(out / name)
    return written


if __name__ == "__main__":
    if len(sys.argv) > 1:
        copies = {Path(sys.argv[1]): COPIES[ROOT / "service" / "api"]}
    else:
        copies = COPIES
    for folder, package_import in copies.items():
        for path in generate(folder, package_import):
            print(f"wrote {path}")
