"""The committed gRPC stubs in service/api/ match protos/ (regenerate: python -m service.api.generate)."""

from service.api.generate import FILES, generate


def test_committed_stubs_match_the_proto(tmp_path, repo_root):
    api = repo_root / "service" / "api"
    generate(tmp_path)
    for name in FILES:
        assert (tmp_path / name).read_text() == (api / name).read_text(), (
            f"service/api/{name} drifted from protos/; run: python -m service.api.generate")
