import json

import numpy as np
import pytest

from characters import build
from service.body.character import load
from service.dance.preparation import DanceOptions, prepare
from service.motion.babble import BabbleConfig
from service.motion.moves import ExplorationConfig

TINY = DanceOptions(babble=BabbleConfig(episodes=4, seed=1), exploration=ExplorationConfig(count=2, seed=1))


@pytest.mark.slow
def test_artifacts_are_cached_and_invalidated_by_the_character_or_the_parameters(tmp_path, coactive_home):
    ch = load("salamander")
    first = prepare(ch, TINY)
    assert not first.cached and first.folder.is_relative_to(coactive_home)
    again = prepare(ch, TINY)
    assert again.cached and again.folder == first.folder
    np.testing.assert_array_equal(again.corpus.poses, first.corpus.poses)
    np.testing.assert_array_equal(again.vocabulary.moves, first.vocabulary.moves)
    assert again.vocabulary.lag == first.vocabulary.lag
    np.testing.assert_array_equal(again.vocabulary.lags, first.vocabulary.lags)

    other_seed = prepare(ch, DanceOptions(babble=BabbleConfig(episodes=4, seed=2), exploration=TINY.exploration))
    assert not other_seed.cached and other_seed.folder != first.folder

    data = json.loads(build.render("salamander"))
    data["links"][0]["mass"] *= 1.1
    edited = tmp_path / "salamander.json"
    edited.write_text(json.dumps(data))
    changed = prepare(load(edited), TINY)
    assert not changed.cached and changed.folder != first.folder


@pytest.mark.slow
def test_an_interrupted_build_is_not_taken_for_a_finished_one(coactive_home):
    ch = load("salamander")
    first = prepare(ch, TINY)
    (first.folder / "complete").unlink()
    assert not prepare(ch, TINY).cached


def test_the_worker_count_shares_one_cache_entry(coactive_home):
    from dataclasses import replace

    from service.dance.preparation import artifact_folder

    ch = load("salamander")
    two = replace(TINY, babble=replace(TINY.babble, workers=2))
    assert artifact_folder(ch, TINY) == artifact_folder(ch, two)
    assert artifact_folder(ch, TINY) != artifact_folder(ch, replace(TINY, babble=replace(TINY.babble, episodes=5)))
