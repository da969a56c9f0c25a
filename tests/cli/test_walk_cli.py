"""`coactive walk` and `coactive gait-plot` through the command's own entry point, on real physics."""

import json
import subprocess
import sys

import pytest

from exporters.usd import read_layer_data
from exporters.validate import validate
from service.cli import main
from service.learning.walking import GAITS

SHORT = ["--train-steps", "64", "--babble-episodes", "8", "--seconds", "2", "--quiet"]


@pytest.mark.slow
def test_walk_trains_then_reuses_a_gait_and_writes_a_valid_clip(tmp_path, capsys):
    out = tmp_path / "slither.usda"
    assert main(["walk", "snake", "--speed", "1", "--coactivations", "1,2,3", *SHORT, "-o", str(out)]) == 0
    first = capsys.readouterr().out
    assert "trained gait in coactivations 1,2,3" in first
    assert validate(out) == []
    data = read_layer_data(out)
    assert data["gait"]["coactivations"] == [1, 2, 3] and data["gait"]["gait"]["speed"] == 1.0
    assert len(data["contacts"]["frames"]) == 10 and len(data["contacts"]["frames"][0]) == 61  # 2 s at 30 Hz
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["measures"]["seconds"] == pytest.approx(2.0)
    again = tmp_path / "again.usda"
    assert main(["walk", "snake", "--speed", "1", "--coactivations", "1,2,3", *SHORT, "-o", str(again)]) == 0
    assert "cached gait" in capsys.readouterr().out
    assert read_layer_data(again)["contacts"] == data["contacts"]  # the same policy replays the same gait
    # a narrower speed reward is another gait: trained anew, and the report says so
    narrow = tmp_path / "narrow.usda"
    assert main(["walk", "snake", "--speed", "1", "--coactivations", "1,2,3", *SHORT, "--velocity-tolerance", "0.5",
                 "-o", str(narrow)]) == 0
    assert "trained gait" in capsys.readouterr().out
    assert json.loads(narrow.with_suffix(".json").read_text())["gait"]["velocity_tolerance"] == 0.5
    png = tmp_path / "feet.png"
    assert main(["gait-plot", str(out), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


HOLDER = """
import fcntl, sys
f = open(sys.argv[1], "a+")
fcntl.flock(f, fcntl.LOCK_EX)
f.seek(0); f.truncate(); f.write("process 4242"); f.flush()
print("held", flush=True)
sys.stdin.read()
"""


@pytest.mark.slow
def test_a_second_training_of_the_same_gait_is_refused_while_one_runs(tmp_path, capsys, coactive_home):
    """Two trainings of one gait key (here --retrain while another process trains it) would share
    a training folder that each starts by clearing; the second is refused and leaves it alone."""
    args = ["walk", "snake", "--speed", "1", "--coactivations", "1,2", *SHORT, "-o", str(tmp_path / "a.usda")]
    assert main(args) == 0
    capsys.readouterr()
    (folder,) = (coactive_home / "gaits").glob("snake-*")
    before = sorted(p.name for p in (folder / "training").iterdir())
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder / "training.lock")],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main([*args, "--retrain"]) == 3
        err = capsys.readouterr().err
        assert "this gait is being trained already (by process 4242" in err and str(folder) in err
        assert sorted(p.name for p in (folder / "training").iterdir()) == before
    finally:
        holder.communicate("")  # closing its stdin ends it, and the system frees its lock
    assert main([*args, "--retrain"]) == 0
    assert "trained gait" in capsys.readouterr().out


@pytest.mark.slow
def test_walk_with_an_automatic_selection_reports_the_coactivations_training_kept(tmp_path, capsys):
    out = tmp_path / "auto.usda"
    # 64 steps judge the gates where they start (all open); test_gait_gates shows them closing under training
    assert main(["walk", "snake", "--speed", "1", "--auto", "3", "--sparsity", "50", *SHORT, "-o", str(out)]) == 0
    said = capsys.readouterr().out
    report = json.loads(out.with_suffix(".json").read_text())
    kept = report["coactivations"]
    assert kept and set(kept) <= {1, 2, 3} and kept == sorted(kept)
    assert f"trained gait in coactivations {','.join(map(str, kept))}" in said
    assert report["selection"] == {"kind": "auto", "k": 3, "indices": [], "seed": 0, "sparsity": 50.0}
    assert report["measures"]["seconds"] == pytest.approx(2.0) and validate(out) == []
    again = tmp_path / "again.usda"
    assert main(["walk", "snake", "--speed", "1", "--auto", "3", "--sparsity", "50", *SHORT, "-o", str(again)]) == 0
    assert "cached gait" in capsys.readouterr().out
    assert json.loads(again.with_suffix(".json").read_text())["coactivations"] == kept


@pytest.mark.slow
def test_a_cached_gait_is_trained_further_on_request(tmp_path, capsys):
    walk = ["walk", "snake", "--speed", "1", "--top", "2", "--babble-episodes", "8", "--seconds", "1", "--quiet"]
    # budgets of whole default rollouts (1024 steps), so that both trainings have the same PPO settings
    assert main([*walk, "--train-steps", "1024", "-o", str(tmp_path / "a.usda")]) == 0
    capsys.readouterr()
    # what it has trained already is not further
    assert main([*walk, "--train-steps", "1024", "--train-further", "-o", str(tmp_path / "b.usda")]) == 3
    assert "has run 1024 steps; give --train-steps above that" in capsys.readouterr().err
    # another exploration noise is another training, which the cache does not hold
    assert main([*walk, "--train-steps", "2048", "--log-std", "-1.5", "--train-further", "-o", str(tmp_path / "x.usda")]) == 3
    assert "no cached training of this gait with these PPO settings" in capsys.readouterr().err
    assert main([*walk, "--train-steps", "2048", "--train-further", "-o", str(tmp_path / "c.usda")]) == 0
    assert "its training taken up from the checkpoint of step 1024" in capsys.readouterr().out
    report = json.loads((tmp_path / "c.json").read_text())
    assert report["policy"]["origin"] == "trained" and report["policy"]["resumed_from"] == 1024
    assert report["policy"]["steps"] == 2048
    # and without the flag the further-trained gait is the one played
    assert main([*walk, "--train-steps", "1024", "-o", str(tmp_path / "d.usda")]) == 0
    assert "cached gait" in capsys.readouterr().out
    assert json.loads((tmp_path / "d.json").read_text())["policy"]["steps"] == report["policy"]["steps"]


@pytest.mark.slow
def test_a_run_names_the_feet_that_take_turns_and_reports_how_they_did(tmp_path, capsys):
    run = ["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", *SHORT]
    feet = ["--alternate", "left_heel,right_heel", "--clock-hz", "1.5"]
    out = tmp_path / "run.usda"
    assert main([*run, *feet, "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "trained gait" in said
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["gait"]["alternate"] == ["left_heel", "right_heel"] and report["gait"]["alternation_weight"] == 0.4
    sides = report["measures"]["sides"]
    assert sum(sides.values()) == pytest.approx(1.0) and set(sides) == {"one_down", "both_down", "neither_down"}
    turns = report["measures"]["turns"]
    assert len(turns) == 2 and all(0.0 <= t[half] <= 1.0 for t in turns for half in ("stance", "swing"))
    assert f"left_heel {turns[0]['stance']:.0%} / {turns[0]['swing']:.0%}" in said
    # a run's checkpoints are judged on their footfalls too, not on speed and survival alone
    assert all(0.0 <= v["alternation"] <= 1.0 for v in report["policy"]["validation"])
    assert validate(out) == []
    assert main([*run, *feet, "-o", str(tmp_path / "again.usda")]) == 0
    assert "cached gait" in capsys.readouterr().out
    # the footfalls are part of the gait: without them another policy trains
    assert main([*run, "-o", str(tmp_path / "hop.usda")]) == 0
    assert "trained gait" in capsys.readouterr().out
    assert "sides" not in json.loads((tmp_path / "hop.json").read_text())["measures"]
    # a rhythm under the policy is part of the gait as well, laid on the selection's rows
    assert main([*run, *feet, "--pattern", "9:-0.3@0.75", "-o", str(tmp_path / "paced.usda")]) == 0
    assert "trained gait" in capsys.readouterr().out
    paced = json.loads((tmp_path / "paced.json").read_text())["gait"]
    assert paced["pattern"] == [0.0, -0.3] and paced["pattern_phase"] == [0.0, 0.75]


@pytest.mark.parametrize("args, words", [
    (["walk", "snake", "--speed", "1", "--sparsity", "0.1"], "give --auto too"),
    (["walk", "snake", "--speed", "1", "--auto", "3", "--sparsity", "-1"], "must be 0 or more"),
    (["walk", "snake", "--speed", "1", "--auto", "99"], "k must be from 1 to 27"),
    (["walk", "dragon", "--speed", "1"], "dragon"),
    (["walk", "snake", "--speed", "0"], "--speed must be a positive"),
    (["walk", "snake", "--speed", "-2"], "--speed must be a positive"),
    (["walk", "snake", "--speed", "1", "--coactivations", "0,99"], "from 1 to 27"),
    (["walk", "snake", "--speed", "1", "--coactivations", "1,a"], "'a' is not an index"),
    (["walk", "snake", "--speed", "1", "--seconds", "0"], "--seconds must be positive"),
    (["walk", "snake", "--speed", "1", "-o", "nowhere/x.usda"], "does not exist"),
    (["walk", "snake", "--speed", "1", "-o", "x.txt"], "must end in .usda"),
    (["walk", "snake", "--speed", "1", "--axial-friction", "2"], "axial friction"),
    (["walk", "snake", "--speed", "1", "--train-further"], "no cached training of this gait"),
    (["walk", "kangaroo", "--speed", "0.5", "--alternation-weight", "0.5"], "give --alternate too"),
    (["walk", "kangaroo", "--speed", "0.5", "--alternate", "left_heel"], "two link names"),
    (["walk", "kangaroo", "--speed", "0.5", "--alternate", "left_heel,hoof"], "no link 'hoof'; its links are"),
    (["walk", "kangaroo", "--speed", "0.5", "--alternate", "left_heel,right_heel", "--clock-hz", "0"],
     "follow the clock"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9"], "INDEX:AMPLITUDE or"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9:x"], "INDEX:AMPLITUDE or"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9:0.3@y"], "INDEX:AMPLITUDE@PHASE"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9:0.3@1.5"], "from 0 up to 1"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9:0.1,9:0.2"], "each coactivation once"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "4:0.3"],
     "the pattern names [4], outside the control space (coactivations 1,9)"),
    (["walk", "kangaroo", "--speed", "0.5", "--coactivations", "1,9", "--pattern", "9:1.5"], "within [-1, 1]"),
    (["walk", "kangaroo", "--speed", "0.5", "--auto", "4", "--pattern", "1:0.3"], "give --coactivations instead"),
    (["walk", "snake", "--speed", "1", "--log-std", "3"], "--log-std must be from -5 to 1"),
    (["walk", "snake", "--speed", "1", "--log-std", "nan"], "--log-std must be from -5 to 1"),
    (["walk", "snake", "--speed", "1", "--max-joint-velocity", "0"], "the blow-up rule's joint speed must be a positive"),
    (["walk", "snake", "--speed", "2", "--start-from", str(GAITS / "snake-1mps-top4.pt"), "--policy",
      str(GAITS / "snake-1mps-top4.pt")], "give one of them"),
    (["walk", "snake", "--speed", "2", "--top", "4", "--start-from", str(GAITS / "cheetah-1mps-top8.pt")],
     "cannot start from"),
    (["walk", "snake", "--speed", "2", "--start-from", "missing.pt"], "no gait policy at missing.pt"),
    (["walk", "snake", "--speed", "1", "--velocity-tolerance", "0"], "the speed reward's tolerance must be a positive"),
    (["walk", "snake", "--speed", "1", "--velocity-tolerance", "nan"], "the speed reward's tolerance must be a positive"),
])
def test_bad_walk_input_is_one_clear_error(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # a writable -o first, so that each case meets its own error (a later -o wins)
    assert main([args[0], "-o", "w.usda", *args[1:], "--babble-episodes", "8", "--train-steps", "64", "-q"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("coactive: error:") and words in err
    assert not list(tmp_path.glob("*.usda")) and not list(tmp_path.glob("*.json"))


def test_gait_plot_refuses_what_is_no_gait_clip(tmp_path, capsys):
    assert main(["gait-plot", str(tmp_path / "none.usda")]) == 3
    assert "no gait clip" in capsys.readouterr().err


@pytest.mark.slow
def test_the_committed_kangaroo_run_runs_for_20_s_with_its_feet_taking_turns(tmp_path, capsys):
    """The committed run (policies/README.md), played from rest as `coactive walk --policy` plays it: upright for
    20 s within 25% of its 0.5 m/s, each foot down far more in its stance half of the clock than in its swing half,
    and one foot down more often than both (a run, not a hop)."""
    run = GAITS / "kangaroo-0.5mps-run-c1-3-9-11-12-13-15.pt"
    out = tmp_path / "run.usda"
    assert main(["walk", "kangaroo", "--speed", "0.5", "--policy", str(run), "--seconds", "20", "--quiet",
                 "-o", str(out)]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    m = report["measures"]
    assert m["survived"] and m["seconds"] == pytest.approx(20.0)
    assert abs(m["mean_speed"] - 0.5) <= 0.25 * 0.5, m["mean_speed"]
    assert all(t["stance"] > t["swing"] + 0.2 for t in m["turns"]), m["turns"]
    assert m["sides"]["one_down"] > 2 * m["sides"]["both_down"], m["sides"]
    assert validate(out) == []


@pytest.mark.slow
def test_the_committed_cheetah_trot_keeps_its_diagonal_pairs_taking_turns_for_20_s(tmp_path):
    """The committed trot (policies/README.md), played from rest as `coactive walk --policy` plays it: upright for
    20 s within 25% of its 1 m/s, each diagonal pair down far more in its stance half of the clock than in its
    swing half, one pair down more often than both (a trot, not a shuffle on four paws), and every paw lifting."""
    out = tmp_path / "trot.usda"
    assert main(["walk", "cheetah", "--speed", "1", "--policy", str(GAITS / "cheetah-1mps-trot-top24.pt"),
                 "--seconds", "20", "--quiet", "-o", str(out)]) == 0
    m = json.loads(out.with_suffix(".json").read_text())["measures"]
    assert m["survived"] and m["seconds"] == pytest.approx(20.0)
    assert abs(m["mean_speed"] - 1.0) <= 0.25, m["mean_speed"]
    assert all(t["stance"] > t["swing"] + 0.3 for t in m["turns"]), m["turns"]
    assert m["sides"]["one_down"] > 1.5 * m["sides"]["both_down"], m["sides"]
    duty = m["duty_factor"]
    assert all(0.3 < duty[p] < 0.85 for p in ("fl_paw", "fr_paw", "hl_paw", "hr_paw")), duty
    assert duty["head"] == 0.0, duty
    assert validate(out) == []


@pytest.mark.slow
@pytest.mark.parametrize("name, speed", [("cheetah-1mps-top8.pt", 1.0),
                                         ("cheetah-2mps-c1-2-3-4-5-6-7-8-11-16-17.pt", 2.0)])
def test_the_committed_cheetah_gaits_carry_it_on_its_four_paws_for_20_s(tmp_path, name, speed):
    """The committed 1 and 2 m/s gaits (policies/README.md), played from rest as `coactive walk --policy` plays them:
    upright for 20 s within 25% of the target, every paw down part of the time and none held up or planted
    throughout, the head never on the ground and the tail's tip at most brushing it (the 2 m/s gait's does, in
    under 1% of the frames)."""
    out = tmp_path / "walk.usda"
    assert main(["walk", "cheetah", "--speed", str(speed), "--policy", str(GAITS / name), "--seconds", "20", "--quiet",
                 "-o", str(out)]) == 0
    m = json.loads(out.with_suffix(".json").read_text())["measures"]
    assert m["survived"] and m["seconds"] == pytest.approx(20.0)
    assert abs(m["mean_speed"] - speed) <= 0.25 * speed, m["mean_speed"]
    duty = m["duty_factor"]
    assert all(0.3 < duty[p] < 0.95 for p in ("fl_paw", "fr_paw", "hl_paw", "hr_paw")), duty
    assert duty["head"] == 0.0 and duty["tail3"] < 0.02, duty
    assert validate(out) == []
