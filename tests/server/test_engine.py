"""The Engine's caches are bounded: their keys are the clients' choice (songs, characters, beam widths, seeds)."""

import os
from types import SimpleNamespace

import numpy as np

from service.server import engine as engine_module
from service.server.config import Config
from service.server.db import Store
from service.server.engine import Engine, Lru


def test_the_editing_contexts_of_many_seeds_stay_within_their_bound(tmp_path):
    engine = Engine(Config(), Store(tmp_path / "store"), executor=None)
    analysis = {"count_melody": np.zeros((4, 8)).tolist(), "count_segments": [0, 0, 1, 1]}
    engine.analysis = lambda song_id, path=None: analysis
    engine.vocabulary = lambda name, energy="calm": SimpleNamespace(features=[], graph=None)
    for seed in range(3 * engine_module.CONTEXTS):
        engine.context("song", "salamander", 8, seed)
    assert len(engine.contexts) == engine_module.CONTEXTS
    newest = engine.context("song", "salamander", 8, 3 * engine_module.CONTEXTS - 1)
    assert engine.context("song", "salamander", 8, 3 * engine_module.CONTEXTS - 1) is newest  # still cached


def test_the_least_recently_used_entry_goes_first():
    cache = Lru(2)
    cache.setdefault("a", 1)
    cache.setdefault("b", 2)
    assert cache.get("a") == 1  # now b is the oldest
    cache.setdefault("c", 3)
    assert (cache.get("a"), cache.get("b"), cache.get("c"), len(cache)) == (1, None, 3, 2)
    cache.drop(lambda k: k == "a")
    assert cache.get("a") is None and len(cache) == 1


def test_the_search_processes_are_started_with_the_compiled_search_loaded(tmp_path):
    from service.executor import LocalExecutor

    executor = LocalExecutor(workers=2)
    engine = Engine(Config(workers=2), Store(tmp_path / "store"), executor)
    try:
        warming = engine.warm_searches()
        assert engine.warm_searches() is warming  # once
        pids = warming.result(timeout=120)
        assert len(pids) == 2 and os.getpid() not in pids  # it ran in the long-lived search processes
        assert executor._pool is not None  # which are now up for the first Recommend
    finally:
        engine.shutdown()
