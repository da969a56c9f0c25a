"""Both committed copies of the gRPC stubs match protos/ (regenerate: python -m service.api.generate)."""

import pytest

from service.api.generate import COPIES, FILES, generate


@pytest.mark.parametrize("folder", list(COPIES), ids=lambda f: f.parent.name + "/" + f.name)
def test_committed_stubs_match_the_proto(tmp_path, repo_root, folder):
    generate(tmp_path, COPIES[folder])
    for name in FILES:
        assert (tmp_path / name).read_text() == (folder / name).read_text(), (
            f"{folder.relative_to(repo_root)}/{name} drifted from protos/; run: python -m service.api.generate")
