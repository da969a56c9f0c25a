"""The Ray side of the executor interface, on a real local Ray session (one for the file).

The same behaviour as LocalExecutor: progress from inside the remote task, errors
re-raised, a dying worker, cancellation, the bound; map gives the local map's results
on real physics; RayVecEnv steps CartPole exactly as SB3's DummyVecEnv does.
"""

import os
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from service.body import character  # noqa: E402
from service.body.physics import World  # noqa: E402
from service.executor import (  # noqa: E402
    LOCAL_RAY_START_SECONDS,
    Busy,
    Cancelled,
    ExecutorError,
    LocalExecutor,
    RayExecutor,
    WorkerDied,
    make_executor,
    start_local_ray,
)
from service.learning.ray_vec_env import RayVecEnv  # noqa: E402
from service.motion.moves import ExplorationConfig, ValidityConfig, random_move, simulate_move  # noqa: E402


def count(n, progress):
    for i in range(n):
        progress("counting", i + 1, n)
    return n, os.getpid()


def fail(progress):
    raise ValueError("bad move 3")


def die(progress):
    os._exit(3)


def sleep(seconds, progress):
    time.sleep(seconds)
    return seconds


_WORLDS: dict[str, tuple[World, int]] = {}
BUILT = {"worlds": 0}


def validate(move) -> tuple[bool, str, int, int]:
    """One salamander move in physics on a world cached per process: (valid, reason, pid, worlds built here)."""
    if "salamander" not in _WORLDS:
        ch = character.load("salamander")
        world = World(ch)
        world.set_pose(np.zeros(ch.dof_count))
        for _ in range(round(ValidityConfig().settle / world.dt)):
            world.drive(np.zeros(ch.dof_count))
            world.step()
        _WORLDS["salamander"] = (world, world.save())
        BUILT["worlds"] += 1
    world, rest = _WORLDS["salamander"]
    traj = simulate_move(world, move, ValidityConfig(periods=1), rest_state=rest)
    return traj.valid, traj.reason, os.getpid(), BUILT["worlds"]


@pytest.fixture(scope="module")
def session():
    start_local_ray(ray, 2)  # the product's own start, patient when the test run keeps both cores busy
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def executor(session):
    ex = make_executor(workers=2, queue=1, ray="local")
    assert isinstance(ex, RayExecutor)
    yield ex
    ex.shutdown()


def test_progress_results_and_errors_come_back_from_a_ray_worker(executor):
    seen = []
    task = executor.submit(count, 4, on_progress=lambda *p: seen.append(p))
    n, pid = task.result(120)
    assert n == 4 and pid != os.getpid()
    assert seen == [("counting", float(i), 4.0) for i in range(1, 5)]
    assert task.progress == ("counting", 4.0, 4.0) and task.done()
    with pytest.raises(ValueError, match="bad move 3"):
        executor.submit(fail).result(120)


def test_a_worker_that_dies_gives_worker_died(executor):
    with pytest.raises(WorkerDied, match="Ray worker ended"):
        executor.submit(die).result(120)
    assert executor.submit(count, 1).result(120)[0] == 1


def test_cancel_ends_running_tasks_and_the_queue_is_bounded(executor):
    tasks = [executor.submit(sleep, 60) for _ in range(3)]
    with pytest.raises(Busy, match="busy"):
        executor.submit(sleep, 0)
    for t in tasks:
        t.cancel()
    for t in tasks:
        with pytest.raises(Cancelled):
            t.result(60)
    assert executor.submit(count, 2).result(120)[0] == 2


def test_map_gives_the_local_map_on_real_physics_and_reuses_each_worker_world(executor):
    ch = character.load("salamander")
    rng = np.random.default_rng(5)
    moves = [random_move(ch, rng, ExplorationConfig()) for _ in range(4)]
    local = LocalExecutor(workers=2)
    try:
        expected = local.map(validate, moves)
    finally:
        local.shutdown()
    got = executor.map(validate, moves)
    assert [r[:2] for r in got] == [r[:2] for r in expected]
    assert all(r[2] != os.getpid() for r in got)
    assert all(r[3] == 1 for r in got), "each Ray worker process builds its world once"
    assert executor.map(validate, moves[:2], chunksize=2)[0][:2] == expected[0][:2]
    with pytest.raises(TypeError):
        executor.map(validate, [None])


def cartpole():
    return gym.make("CartPole-v1")


def test_ray_vec_env_steps_cartpole_exactly_as_dummy_vec_env(session):
    ray_env, dummy = RayVecEnv([cartpole, cartpole], ray="local"), DummyVecEnv([cartpole, cartpole])
    try:
        for env in (ray_env, dummy):
            env.seed(11)
            env.action_space.seed(0)
        assert np.array_equal(ray_env.reset(), dummy.reset())
        actions = np.random.default_rng(0).integers(0, 2, size=(60, 2))
        ends = 0
        for a in actions:
            o1, r1, d1, i1 = ray_env.step(a)
            o2, r2, d2, i2 = dummy.step(a)
            assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
            for x, y in zip(i1, i2):
                assert x.keys() == y.keys() and x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
                if "terminal_observation" in x:
                    ends += 1
                    assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
        assert ends > 0, "the episodes ended and were reset within 60 random steps"
        assert ray_env.get_attr("spec")[0].id == "CartPole-v1"
        ray_env.set_attr("marker", 7, indices=[1])
        assert ray_env.get_attr("marker", indices=1) == [7]
        assert ray_env.env_method("get_wrapper_attr", "marker", indices=[1]) == [7]
        assert ray_env.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    finally:
        ray_env.close()
        dummy.close()


def test_ppo_on_ray_actors_learns_exactly_what_it_learns_on_dummy_vec_env(session):
    def learn(env):
        try:
            model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
            model.learn(256)
            return model.num_timesteps, model.policy.state_dict()
        finally:
            env.close()

    steps, on_ray = learn(RayVecEnv([cartpole, cartpole], ray="local"))
    _, on_dummy = learn(DummyVecEnv([cartpole, cartpole]))
    assert steps >= 256
    assert all(torch.equal(on_ray[k], on_dummy[k]) for k in on_dummy)


def test_more_environments_than_the_cluster_has_cpus_is_a_clear_error(session):
    with pytest.raises(ExecutorError, match="did not start within 3 s on a Ray cluster of 2 CPUs"):
        RayVecEnv([cartpole] * 3, ray="local", start_timeout=3)


@pytest.mark.slow
def test_serve_with_ray_local_answers_health_and_a_bad_address_is_refused(tmp_path):
    import subprocess
    import sys

    from service.server.local_server import LocalServer

    server = LocalServer(tmp_path, "--ray", "local", "--workers", "1")
    try:
        assert server.proc.poll() is None
    finally:
        server.stop()
    assert "Started a local Ray instance" in (tmp_path / "server.log").read_text()
    env = dict(os.environ, COACTIVE_HOME=str(tmp_path))
    done = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--port", "0", "--ray", "127.0.0.1:1"],
                          capture_output=True, text=True, env=env, timeout=60)
    assert done.returncode != 0 and "cannot reach the Ray cluster at 127.0.0.1:1" in done.stderr
    assert done.stderr.strip().count("\n") == 0, done.stderr


def test_a_local_ray_start_waits_longer_for_its_gcs_and_keeps_an_operators_wait(monkeypatch):
    """Ray waits 30 s for its GCS server by default, which a busy two-core machine can pass; the
    local start asks for LOCAL_RAY_START_SECONDS unless the operator set the wait."""
    seen = []

    class Recorder:  # stands in for the ray module: records the wait in force when init is called
        def init(self, **kwargs):
            seen.append((os.environ.get("RAY_gcs_server_port_wait_time_s"), kwargs["num_cpus"]))

    monkeypatch.delenv("RAY_gcs_server_port_wait_time_s", raising=False)
    start_local_ray(Recorder(), 3)
    monkeypatch.setenv("RAY_gcs_server_port_wait_time_s", "7")
    start_local_ray(Recorder(), 2)
    assert seen == [(str(LOCAL_RAY_START_SECONDS), 3), ("7", 2)]
