"""Training the dance controller (real SB3 PPO), checkpoints and resume, and dancing with a policy."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import soundfile as sf

from service.body.character import load
from service.cli import main
from service.dance.controller import (
    POLICIES,
    ControlConfig,
    ControllerError,
    choose_controller,
    load_policy,
    perform_with_policy,
)
from service.dance.performance import perform
from service.learning.dance_env import practice_score
from service.learning.dance_policy import (
    TRAINED_BEAT_FEEDBACK,
    TrainConfig,
    TrainingError,
    export_policy,
    latest_checkpoint,
    train,
)

LEAD = 0.033
TRAINABLE_CONTROLS = ("beat_weight", "beat_feedback", "balance_guard", "balance_reflex", "residual")
ADDED_OFF = {"balance_guard": 0.0, "balance_reflex": 0.0, "residual": 0.0}  # controls added since some policies were trained: off in them, as by default
TINY = TrainConfig(steps=192, workers=1, n_steps=32, batch_size=32, epochs=1, checkpoint_every=64, promote_after=2,
                   validation_episodes=1, validation_level=0)

KILLED_RUN = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from service.body.character import load
    from service.learning.dance_policy import TrainConfig, train

    folder, moves = sys.argv[1], np.load(sys.argv[2])

    def kill_after(done, total):
        if done >= 100:  # past the checkpoint at 64, before the next at 128
            os.kill(os.getpid(), signal.SIGKILL)

    config = TrainConfig(steps=192, workers=1, n_steps=32, batch_size=32, epochs=1, checkpoint_every=64,
                         promote_after=2, validation_episodes=1, validation_level=0)
    train(load("salamander"), moves, 0.033, folder, config, progress=kill_after)
""")


@pytest.fixture(scope="module")
def trained(tmp_path_factory, salamander, salamander_moves):
    """A run killed with SIGKILL after its first checkpoint, then resumed to the end."""
    folder = tmp_path_factory.mktemp("train")
    moves = np.array(salamander_moves.moves)
    np.save(folder / "moves.npy", moves)
    killed = subprocess.run([sys.executable, "-c", KILLED_RUN, str(folder / "run"), str(folder / "moves.npy")],
                            capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert killed.returncode == -9, killed.stderr
    before = latest_checkpoint(folder / "run")
    seen = []
    state = train(salamander, moves, LEAD, folder / "run", TINY, resume=True, progress=lambda d, t: seen.append(d))
    return folder, moves, before, seen, state


def test_resume_after_a_kill_continues_from_the_last_checkpoint(trained):
    folder, _, before, seen, state = trained
    assert before is not None
    _, checkpointed = before
    assert checkpointed["steps"] == 64  # the kill at step 100 lost less than one interval
    assert seen[0] == 65 and seen[-1] == TINY.steps
    assert state["steps"] == TINY.steps and state["model"].num_timesteps == TINY.steps
    assert latest_checkpoint(folder / "run")[1]["steps"] == TINY.steps
    judged = [v["steps"] for v in state["validations"]]
    assert judged == [0, 64, 128, 192]  # the checkpoint the kill lost was judged again after the resume
    assert state["best"]["value"] == max(v["value"] for v in state["validations"])
    assert (folder / "run" / "best" / "model.zip").exists()


def test_resume_with_other_control_settings_is_refused(trained, salamander):
    from dataclasses import replace

    folder, moves, _, _, state = trained
    other = replace(TINY, control=ControlConfig(beat_weight=2.0))
    with pytest.raises(TrainingError, match=r"other control settings \(beat_weight=0.5\); resume with the same"):
        train(salamander, moves, LEAD, folder / "run", other, resume=True)
    assert latest_checkpoint(folder / "run")[1]["steps"] == TINY.steps  # nothing was touched


def test_training_with_beat_feedback_judges_the_bare_clock_too(tmp_path, salamander, salamander_moves):
    from dataclasses import replace

    from service.dance.controller import training_gain

    config = replace(TINY, steps=64, control=ControlConfig(beat_feedback=0.5))
    state = train(salamander, np.array(salamander_moves.moves), LEAD, tmp_path / "fed", config)
    clock, judged = state["clock_validation"], state["validations"]
    assert set(clock) == set(judged[0]) - {"steps"} and 0.0 <= clock["value"] <= 1.0
    meta = {"validation": judged, "exported_steps": state["best"]["steps"], "clock_validation": clock}
    assert training_gain(meta) == pytest.approx(state["best"]["value"] - clock["value"])
    assert latest_checkpoint(tmp_path / "fed")[1]["clock_validation"] == clock  # kept for a resume


def test_a_residual_policy_trained_on_tiers_acts_on_every_target_and_dances_a_whole_score(tmp_path, salamander,
                                                                                          salamander_moves):
    from dataclasses import asdict, replace

    moves = np.array(salamander_moves.moves)
    control = ControlConfig(beat_feedback=0.5, residual=0.3)
    config = replace(TINY, steps=64, control=control)
    state = train(salamander, moves, LEAD, tmp_path / "wide", config, move_tiers=np.arange(len(moves)) % 3)
    path = export_policy(tmp_path / "wide.pt", state["best_model"], state["best_normalizer"],
                         {"character": "salamander", "moves": moves, "control": asdict(control)})
    policy = load_policy(path)
    assert len(policy.layers[-1][1]) == len(salamander.joints) + salamander.dof_count
    assert policy.control.residual == 0.3
    score = practice_score(np.random.default_rng(5), moves, 1, control)
    perf = perform_with_policy(salamander, score, policy, lead=LEAD)
    assert len(perf.frame_times) >= int(score.duration * 30) - 1


def test_set_aside_keeps_the_judges_moves_from_practice():
    from service.learning.dance_policy import set_aside, split_moves

    train_idx, held = split_moves(np.zeros((24, 3, 2)))
    practised, judged = set_aside(train_idx, 4)
    assert len(judged) == 4 and len(practised) == len(train_idx) - 4
    assert set(practised).isdisjoint(judged) and set(practised) | set(judged) == set(train_idx)
    assert set(judged).isdisjoint(held)
    assert np.all(np.diff(np.searchsorted(train_idx, judged)) >= 4)  # spread over the vocabulary, not its tail
    assert np.array_equal(set_aside(train_idx, 4)[1], judged)
    same, also = set_aside(train_idx, 0)
    assert np.array_equal(same, train_idx) and np.array_equal(also, train_idx)
    with pytest.raises(TrainingError, match=r"cannot set 18 of 18 practice moves aside.*0 to 17"):
        set_aside(train_idx, 18)


def test_training_with_validation_moves_keeps_them_from_practice_and_resumes_only_with_them(tmp_path, salamander, salamander_moves):
    from dataclasses import replace

    moves = np.array(salamander_moves.moves)
    config = replace(TINY, steps=64, validation_moves=1)
    state = train(salamander, moves, LEAD, tmp_path / "aside", config)
    practised, judged, held = (set(map(int, state[k])) for k in ("train_moves", "judged_moves", "held_out_moves"))
    assert len(judged) == 1 and practised and practised.isdisjoint(judged) and practised.isdisjoint(held)
    assert practised | judged | held == set(range(len(moves)))
    assert latest_checkpoint(tmp_path / "aside")[1]["validation_moves"] == 1
    with pytest.raises(TrainingError, match="set 1 practice moves aside for the judge; resume with --validation-moves 1"):
        train(salamander, moves, LEAD, tmp_path / "aside", replace(config, validation_moves=0), resume=True)
    assert latest_checkpoint(tmp_path / "aside")[1]["steps"] == 64  # nothing was touched


def test_resume_without_a_checkpoint_says_so(tmp_path, salamander, salamander_moves):
    with pytest.raises(TrainingError, match="nothing to resume"):
        train(salamander, np.array(salamander_moves.moves), LEAD, tmp_path / "empty", TINY, resume=True)


def test_exported_policy_acts_like_the_trained_model(trained, tmp_path):
    folder, moves, _, _, state = trained
    path = export_policy(tmp_path / "p.pt", state["model"], state["normalizer"],
                         {"character": "salamander", "moves": moves, "control": {**ControlConfig().__dict__}})
    assert path.stat().st_size < 400_000
    policy = load_policy(path)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.normal(size=state["normalizer"].observation_space.shape).astype(np.float32) * 3
        expected, _ = state["model"].predict(state["normalizer"].normalize_obs(obs), deterministic=True)
        np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)
    np.testing.assert_allclose(policy.moves, moves)


def test_a_corrupt_policy_file_is_refused(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(ControllerError, match="not a dance policy"):
        load_policy(bad)
    with pytest.raises(ControllerError, match="no dance policy"):
        load_policy(tmp_path / "missing.pt")


def test_without_a_policy_the_performance_is_the_open_loop_clocks(salamander, salamander_moves):
    score = practice_score(np.random.default_rng(1), np.array(salamander_moves.moves), 1, ControlConfig())
    clock = perform(salamander, score, lead=LEAD)
    staged = perform_with_policy(salamander, score, None, lead=LEAD)
    assert staged.link_positions.shape == clock.link_positions.shape
    np.testing.assert_allclose(staged.link_positions, clock.link_positions, atol=1e-6)
    np.testing.assert_allclose(staged.body_speed, clock.body_speed, atol=1e-6)
    # the clock is open loop whatever control it is weighed with: no beat feedback, guard nor reflex without a policy
    fed = perform_with_policy(salamander, score, None, lead=LEAD,
                              control=ControlConfig(beat_feedback=0.5, balance_guard=1.0, balance_reflex=1.0))
    np.testing.assert_array_equal(fed.body_speed, staged.body_speed)


def test_perform_with_a_trained_policy_gives_a_whole_performance(trained, salamander, tmp_path):
    folder, moves, _, _, state = trained
    path = export_policy(tmp_path / "p.pt", state["model"], state["normalizer"],
                         {"moves": moves, "control": {**ControlConfig().__dict__}})
    score = practice_score(np.random.default_rng(2), moves, 0, ControlConfig())
    perf = perform_with_policy(salamander, score, load_policy(path), lead=LEAD)
    assert perf.fps == pytest.approx(30.0)
    assert len(perf.frame_times) == int(np.ceil(score.duration / (1 / 240))) // 8 + 1
    assert perf.link_positions.shape == (len(perf.frame_times), len(salamander.links), 3)
    assert np.isfinite(perf.link_positions).all() and np.isfinite(perf.body_speed).all()
    assert perf.body_speed.max() > 0.01  # it moved


def test_choose_controller(salamander, tmp_path, monkeypatch):
    import torch

    from service.dance import controller

    assert choose_controller(salamander, "any", "clock") == ("open-loop beat clock", None)
    with pytest.raises(ControllerError, match="unknown controller"):
        choose_controller(salamander, "any", "fast")
    committed = POLICIES / "salamander.pt"
    key = load_policy(committed).meta["vocabulary"]
    blob = torch.load(committed, weights_only=True)
    monkeypatch.setattr(controller, "POLICIES", tmp_path)
    mine = tmp_path / "salamander.pt"

    # without beat feedback step 0 is the clock: a committed policy that training improved (exported after
    # step 0) is the default on its own vocabulary
    blob["meta"]["control"]["beat_feedback"] = 0.0
    blob["meta"].pop("clock_validation", None)
    blob["meta"]["exported_steps"] = 10000
    blob["meta"]["validation"] = [{"steps": 0, "value": 0.80}, {"steps": 10000, "value": 0.83}]
    torch.save(blob, mine)
    label, policy = choose_controller(salamander, key, "auto")
    assert label == f"policy {mine}" and policy is not None
    label, policy = choose_controller(salamander, "salamander-other", "auto")
    assert label.startswith("open-loop beat clock") and policy is None
    label, policy = choose_controller(salamander, "salamander-other", "policy")
    assert label.startswith(f"policy {mine}") and policy is not None

    # one that improved on the clock by less than the validation's noise: auto keeps the clock
    blob["meta"]["validation"][1]["value"] = 0.805
    torch.save(blob, mine)
    label, policy = choose_controller(salamander, key, "auto")
    assert label == f"open-loop beat clock (policy {mine} improved on it by only +0.005 validation BAS in training, " \
        "under 0.01)" and policy is None
    assert choose_controller(salamander, key, "policy")[1] is not None

    # one exported at step 0 is the clock with near-zero corrections: auto keeps the clock
    blob["meta"]["exported_steps"] = 0
    torch.save(blob, mine)
    label, policy = choose_controller(salamander, key, "auto")
    assert label == f"open-loop beat clock (policy {mine} did not improve on it in training)"
    assert policy is None
    label, policy = choose_controller(salamander, key, "policy")
    assert label == f"policy {mine}" and policy is not None

    # with beat feedback, step 0 is more than the clock: it is judged against the bare clock's own validation
    blob["meta"]["control"]["beat_feedback"] = 0.5
    blob["meta"]["clock_validation"] = {"value": 0.78}
    torch.save(blob, mine)
    label, policy = choose_controller(salamander, key, "auto")
    assert label == f"policy {mine}" and policy is not None and policy.control.beat_feedback == 0.5
    blob["meta"]["clock_validation"] = {"value": 0.795}
    torch.save(blob, mine)
    label, policy = choose_controller(salamander, key, "auto")
    assert label == f"open-loop beat clock (policy {mine} improved on it by only +0.005 validation BAS in training, " \
        "under 0.01)" and policy is None


def coactive(*args, home):
    env = dict(os.environ, COACTIVE_HOME=str(home))
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=600)


@pytest.mark.slow
def test_dance_says_which_controller_it_used(tmp_path):
    from service.music.songgen import SongSpec, synthesize

    s = synthesize(SongSpec(bpm=124.0, duration=12.0, arrangement=(("verse", 2), ("chorus", 2))), seed=3)
    song = tmp_path / "short.wav"
    sf.write(song, s.y, s.sr)
    small = ["--moves", "2", "--babble-episodes", "4", "--quiet"]
    for controller, said in (("policy", f"policy {POLICIES / 'salamander.pt'}"), ("clock", "open-loop beat clock")):
        out = tmp_path / f"{controller}.usda"
        run = coactive("dance", song, "-o", out, "--controller", controller, *small, home=tmp_path / "home")
        assert run.returncode == 0, run.stderr
        assert f"controller: {said}" in run.stdout
        report = json.loads(out.with_suffix(".json").read_text())
        assert report["controller"].startswith(said)
        assert out.exists() and report["frames"] > 200


@pytest.mark.parametrize("args, words", [
    (["--steps", "0"], "--steps must be at least 1"),
    (["--learning-rate", "0"], "--learning-rate must be above 0"),
    (["--beat-feedback", "1.5"], "--beat-feedback must be from 0 to 1"),
    (["--balance-guard", "0.05"], "--balance-guard must be 0 (off) or from 0.1 to 1"),
    (["--balance-reflex", "-0.5"], "--balance-reflex must be from 0 (off) to 2"),
    (["--residual", "1.5"], "--residual must be from 0 (off) to 1 radians"),
    (["--bold-practice", "-2"], "--bold-practice must be 0 or more"),
    (["--amplitude-curriculum"], "--amplitude-curriculum needs bold moves to practise"),
    (["--energy", "bold", "--bold-practice", "4"], "--energy bold practises the bold vocabulary instead"),
    (["--rollout", "0"], "--rollout must be at least 1"),
    (["--resume", "--checkpoints", "{missing}"], "nothing to resume"),
    (["--beat-weight", "-1"], "--beat-weight must be 0 or more"),
    (["--validation-episodes", "0"], "--validation-episodes must be at least 1"),
    (["--validation-moves", "-1"], "--validation-moves must be 0 or more"),
])
def test_train_dance_refuses_bad_flags(args, words, tmp_path, capsys):
    """In process (`service.cli.main`, which `coactive` runs): each refusal comes before any babble or training."""
    args = [a.format(missing=tmp_path / "none") for a in args]
    assert main(["train-dance", "salamander", *args]) == 3
    assert words in capsys.readouterr().err


@pytest.mark.parametrize("name", __import__("service.body.character", fromlist=["builtin_names"]).builtin_names())
def test_every_builtin_character_has_a_policy_for_its_file_vocabulary_and_controls(name):
    """A committed policy must come from this character file, the default vocabulary and today's ControlConfig
    (but for the beat weight its train-dance command chose)."""
    from dataclasses import asdict

    from service.dance.controller import committed_policy
    from service.dance.preparation import DanceOptions, artifact_folder

    ch = load(name)
    path = committed_policy(ch)
    assert path is not None, f"policies/{name}.pt is missing or of another {name} file: retrain (policies/README.md)"
    policy = load_policy(path)
    assert policy.meta["vocabulary"] == artifact_folder(ch, DanceOptions()).name
    # train-dance --beat-weight, --beat-feedback, --balance-guard, --balance-reflex and --residual may set them;
    # everything else is today's default
    recorded = {**ADDED_OFF, **policy.meta["control"]}
    chosen = {k: recorded[k] for k in TRAINABLE_CONTROLS}
    control = json.loads(json.dumps(asdict(ControlConfig(**chosen))))
    assert recorded == control, "the control settings changed since this policy was trained: retrain it"
    # the recorded command reproduces each: it names the flag, or the flag's own default is the value
    cli_default = {"beat_weight": ControlConfig().beat_weight, "beat_feedback": TRAINED_BEAT_FEEDBACK,
                   "balance_guard": ControlConfig().balance_guard, "balance_reflex": ControlConfig().balance_reflex,
                   "residual": ControlConfig().residual}
    for k in TRAINABLE_CONTROLS:
        flag = "--" + k.replace("_", "-")
        assert f"{flag} {chosen[k]:g}" in policy.meta["command"] or chosen[k] == cli_default[k]
    actions = len(ch.joints) + (ch.dof_count if chosen["residual"] > 0 else 0)
    assert len(policy.layers[-1][1]) == actions and policy.moves.shape[1:] == (ch.dof_count, 2)
