"""Regenerate the Python stubs in service/api/ from protos/ with grpc_tools.protoc.

protoc writes `from coactive.v1 import coactive_pb2`; the stubs live in the package
service.api, so that import is rewritten. tests/server/test_api_stubs.py fails when the
committed stubs drift from the proto.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROTO = "coactive/v1/coactive.proto"
FILES = ("coactive_pb2.py", "coactive_pb2.pyi", "coactive_pb2_grpc.py")


def generate(out: Path) -> list[Path]:
    """Write the stubs into folder `out`; returns their paths."""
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
            text = text.replace("from coactive.v1 import coactive_pb2", "from service.api import coactive_pb2")
            (out / name).write_text(text)
            written.append(out / name)
    return written


if __name__ == "__main__":
    for path in generate(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "service" / "api"):
        print(f"wrote {path}")
