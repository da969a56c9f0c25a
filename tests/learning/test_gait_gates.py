"""Automatic coactivation selection (issue 29): gates on the policy's mean, their sparsity cost, and the pruned
policy that keeps only the open coactivations, checked against the gated policy it came from and through a
real (tiny) PPO run on the snake."""

import numpy as np
import pytest
import torch

from service.body import character as characters
from service.dance.coactivation_cache import prepared_coactivations
from service.learning.gait_gates import GATE_OPEN, GatedPolicy, kept, prune
from service.learning.gait_training import GaitTrainConfig, GaitTrainingError, export_gait_policy, train_gait
from service.motion.babble import BabbleConfig
from service.motion.gait import GaitConfig, GaitError, GaitPolicy, Selection, control_space, load_gait_policy, play_gait, select_rows

TINY = GaitTrainConfig(steps=256, n_steps=128, batch_size=64, epochs=2, checkpoint_every=128, judge_seconds=1.0,
                       log_std=-1.0)
GAIT = GaitConfig(speed=0.5, episode_seconds=1.0, axial_friction=0.2)


def random_policy(rng, k=4, size=20, hidden=8) -> GaitPolicy:
    layers = [(rng.normal(size=(hidden, size)), rng.normal(size=hidden)),
              (rng.normal(size=(hidden, hidden)), rng.normal(size=hidden)),
              (rng.normal(size=(k, hidden)) * 0.3, rng.normal(size=k) * 0.3)]
    return GaitPolicy(layers, rng.normal(size=size), rng.uniform(0.5, 2.0, size), 10.0, rng.normal(size=(k, 6)),
                      rng.uniform(0.5, 2, k), {"config": {}})


def test_a_pruned_policy_acts_as_the_gated_one_with_the_dropped_coactivations_held_at_rest():
    rng = np.random.default_rng(3)
    full = random_policy(rng)
    gates = np.array([0.9, 0.1, 0.7, 0.3])
    keep = kept(gates)
    assert keep.tolist() == [0, 2]
    small = prune(full, gates, keep)
    assert small.basis.shape == (2, 6) and np.array_equal(small.basis, full.basis[[0, 2]])
    assert np.array_equal(small.gains, full.gains[[0, 2]])
    assert small.meta["gate_kept"] == [0, 2] and small.meta["gates"] == gates.tolist()
    for _ in range(5):
        obs = rng.normal(size=20)
        obs[-4:] = rng.uniform(-1, 1, 4)
        obs[-4 + 1], obs[-4 + 3] = 0.0, 0.0  # a dropped coactivation never acts, so its last action is 0
        # the gated policy: the action layer's output times the gates, then clipped, as GatedPolicy's mean is
        x = np.clip((obs - full.obs_mean) / np.sqrt(full.obs_var + 1e-8), -10, 10)
        for w, b in full.layers[:-1]:
            x = np.tanh(w @ x + b)
        gated = np.clip((full.layers[-1][0] @ x + full.layers[-1][1]) * gates, -1, 1)
        assert np.allclose(small.act(np.delete(obs, [20 - 4 + 1, 20 - 4 + 3])), gated[[0, 2]], atol=1e-12)


def test_all_gates_closed_still_keeps_the_widest():
    assert kept(np.array([0.2, 0.45, 0.1])).tolist() == [1]
    assert kept(np.array([GATE_OPEN, 0.1])).tolist() == [0]


def test_the_sparsity_cost_adds_its_gradient_to_each_gate():
    import gymnasium as gym

    obs = gym.spaces.Box(-1, 1, (5,), dtype=np.float32)
    act = gym.spaces.Box(-1, 1, (3,), dtype=np.float32)
    policy = GatedPolicy(obs, act, lambda _: 1e-3, gate_sparsity=0.2, gate_init=0.5, gate_rate=10.0)
    assert np.allclose(policy.gates(), 1 / (1 + np.exp(-0.5)))
    assert any(p is policy.gate_logits for p in policy.optimizer.param_groups[0]["params"])  # Adam moves the gates
    # a loss blind to the gates: what reaches them is the cost's gradient alone, λ·r·g(1-g)
    policy.gate_logits.sum().mul(0).backward()
    g = policy.gates()
    assert np.allclose(policy.gate_logits.grad.numpy(), 0.2 * 10.0 * g * (1 - g), atol=1e-6)
    # in the warm-up the gates get no gradient at all, neither the cost's nor the loss's
    policy.gate_logits.grad = None
    policy.gates_learn = False
    policy.get_distribution(torch.randn(4, 5)).distribution.mean.sum().backward()
    assert np.array_equal(policy.gate_logits.grad.numpy(), np.zeros(3))
    policy.gates_learn = True
    # the mean is gated: a closed gate brings its coactivation's mean to 0
    with torch.no_grad():
        policy.gate_logits[:] = torch.tensor([2.0, -2.0, 0.0])  # r·θ = 20, -20, 0
    features = torch.randn(4, 5)
    dist = policy.get_distribution(features)
    mean = dist.distribution.mean.detach().numpy()
    assert np.allclose(mean[:, 1], 0.0, atol=1e-6) and not np.allclose(mean[:, 0], 0.0)


def test_an_automatic_selection_pools_the_top_k_and_refuses_a_negative_cost():
    assert select_rows(Selection("auto", k=6), object(), 16).tolist() == list(range(6))
    assert Selection("auto", k=6).label() == "auto6" and Selection("auto", k=6, sparsity=0.1).label() == "auto6l0.1"
    with pytest.raises(GaitError, match="sparsity cost .* must be 0 or more"):
        select_rows(Selection("auto", k=6, sparsity=-1.0), object(), 16)


@pytest.mark.slow
def test_a_gated_gait_trains_judges_and_exports_the_coactivations_it_kept(tmp_path_factory, tmp_path):
    snake = characters.load("snake")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("COACTIVE_HOME", str(tmp_path_factory.mktemp("home")))
        coacts, _ = prepared_coactivations(snake, BabbleConfig(episodes=8))
    basis, gains = control_space(snake, coacts, Selection("auto", k=4))
    folder = tmp_path / "training"
    # a cost far above anything the advantage pays, and a learning rate that lets one update show it: the gates
    # judged after that update are all closing, and the ones under GATE_OPEN leave the exported policy
    config = GaitTrainConfig(**{**TINY.__dict__, "learning_rate": 0.05})
    state = train_gait(snake, basis, gains, folder, GAIT, config, gate_sparsity=50.0)
    start = 1 / (1 + np.exp(-1.0))
    first, last = state["validations"][0], state["validations"][-1]
    assert np.allclose(first["gates"], start) and first["kept"] == [0, 1, 2, 3]  # judged before any update
    assert (np.array(last["gates"]) < start - 0.1).all() and len(last["kept"]) < 4
    model = state["best_model"]
    assert isinstance(model.policy, GatedPolicy)
    assert state["best"]["kept"] == kept(model.policy.gates()).tolist()
    path = export_gait_policy(tmp_path / "snake.pt", model, state["best_normalizer"], basis, gains,
                              {"character": "snake", "source_hash": snake.source_hash, "config": GAIT.__dict__})
    policy = load_gait_policy(path)
    assert np.array_equal(policy.basis, basis[state["best"]["kept"]])
    assert len(policy.obs_mean) == len(state["best_normalizer"].obs_rms.mean) - (4 - len(policy.basis))
    run = play_gait(snake, policy, 1.0)
    assert run.actions.shape[1] == len(policy.basis)
    with pytest.raises(GaitTrainingError, match="another gate cost"):
        train_gait(snake, basis, gains, folder, GAIT, config, resume=True, gate_sparsity=0.01)
    more = train_gait(snake, basis, gains, folder, GAIT, GaitTrainConfig(**{**config.__dict__, "steps": 384}),
                      resume=True, gate_sparsity=50.0)
    assert isinstance(more["best_model"].policy, GatedPolicy) and more["steps"] == 384
