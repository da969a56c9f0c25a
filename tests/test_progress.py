"""The terminal progress bar that every long CLI stage draws (`service.progress.progress_bar`)."""

import functools

from tqdm import tqdm

import service.progress
from service.progress import progress_bar


def test_a_bar_survives_work_that_overshoots_its_total(capsys, monkeypatch):
    # tqdm drawing every update, as a slow stage's updates all are drawn
    monkeypatch.setattr(service.progress, "tqdm", functools.partial(tqdm, mininterval=0, miniters=1))
    # PPO collects whole rollouts, so a training of 400000 steps reports 400384: tqdm alone drops its
    # total once n passes it and then fails to format the bar, which lost a finished gait training
    progress = progress_bar()
    for done in (0, 200_000, 400_000, 400_384, 400_384):
        progress("train", done, 400_000)
    assert "400384/400384 steps" in capsys.readouterr().err


def test_a_quiet_bar_writes_nothing(capsys):
    progress = progress_bar(quiet=True)
    progress("train", 10, 5)
    assert capsys.readouterr().err == ""
