import pytest


@pytest.fixture(autouse=True)
def coactive_home(tmp_path_factory, monkeypatch):
    """Every test gets its own artifact store, so none reads another's cache."""
    home = tmp_path_factory.mktemp("coactive-home")
    monkeypatch.setenv("COACTIVE_HOME", str(home))
    return home


@pytest.fixture(scope="session")
def salamander():
    from service.body.character import load

    return load("salamander")


@pytest.fixture(scope="session")
def salamander_moves(salamander):
    """A few valid moves found by random exploration (seeded), shared by the tests that need them."""
    from service.motion.moves import ExplorationConfig, random_exploration

    found = random_exploration(salamander, ExplorationConfig(count=4, seed=3))
    assert len(found.moves) == 4
    return found
