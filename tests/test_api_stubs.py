"""The committed gRPC stubs in service/api/ match protos/ (regenerate: python -m service.api.generate)."""

from pathlib import Path

from service.api.generate import FILES, generate

API = Path(__file__).resolve().parents[1] / "service" / "api"


def test_committed_stubs_match_the_proto(tmp_path):
    generate(tmp_path)
    for name in FILES:
        assert (tmp_path / name).read_text() == (API / name).read_text(), (
            f"service/api/{name} drifted from protos/; run: python -m service.api.generate")
