import numpy as np
import pybullet
import pytest

from service.body.physics import World, euler_from_quat, quat_from_euler, rotate, rotate_by_yaw, yaw_quat


def test_quaternions_follow_pybullets_convention():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform(-1.2, 1.2, (20, 3)):
        q = pybullet.getQuaternionFromEuler([roll, pitch, yaw])
        np.testing.assert_allclose(quat_from_euler(roll, pitch, yaw), q, atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(q), [roll, pitch, yaw], atol=1e-9)
        m = np.array(pybullet.getMatrixFromQuaternion(q)).reshape(3, 3)
        np.testing.assert_allclose(rotate(q, np.array([0.3, -0.2, 0.5])), m @ [0.3, -0.2, 0.5], atol=1e-12)


def test_the_fast_rotations_give_the_general_rotations_floats():
    """A dance step rotates single vectors, and whole bodies by a heading, through shortcuts of `rotate`;
    the policy's observation must not change by a bit."""
    rng = np.random.default_rng(1)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(200, 3)) * rng.choice([1e-3, 1.0, 100.0], (200, 1))
    assert np.array_equal(np.array([rotate(a, b) for a, b in zip(q, v)]), rotate(q, v))
    for yaw in rng.uniform(-4, 4, 50):
        assert np.array_equal(yaw_quat(yaw), quat_from_euler(0.0, 0.0, yaw))
        body = rng.normal(size=(4, 17, 3))
        assert np.array_equal(rotate_by_yaw(yaw_quat(yaw), body), rotate(yaw_quat(yaw), body))


def test_salamander_stands_still_at_rest(salamander):
    with World(salamander) as w:
        w.set_pose(np.zeros(48))
        for _ in range(480):
            w.drive(np.zeros(48))
            w.step()
        assert w.root_up() > 0.95
        assert not w.forbidden_contact()
        feet = {"fl_limb", "fr_limb", "hl_limb", "hr_limb"}
        assert feet <= w.ground_contacts().links
        pos, orn = w.link_frames()
        assert pos.shape == (17, 3) and orn.shape == (17, 4)
        assert np.abs(pos[:, :2]).max() < 0.5


def test_pd_drives_spine_towards_its_target(salamander):
    target = np.zeros(48)
    yaw = [salamander.dof_names.index(f"spine_{k}.yaw") for k in range(3, 13)]
    target[yaw] = 0.3
    with World(salamander) as w:
        w.set_pose(np.zeros(48))
        for _ in range(480):
            w.drive(target)
            w.step()
        angles, _ = w.joint_state()
    assert np.mean(angles[yaw]) == pytest.approx(0.3, abs=0.08)


def test_torque_limits_bound_what_the_motors_apply(salamander):
    limits = np.array([j.max_torque for j in salamander.joints])
    with World(salamander) as w:
        w.set_pose(np.zeros(48))
        target = np.zeros(48)
        target[salamander.dof_names.index("spine_3.yaw")] = 1.0
        for _ in range(60):
            w.drive(target)
            w.step()
            states = w.client.getJointStatesMultiDof(w.body, w.joint_ids)
            applied = np.array([np.linalg.norm(s[3]) for s in states])
            assert np.all(applied <= limits * np.sqrt(3) + 1e-6)


def test_restore_state_replays_exactly(salamander):
    with World(salamander) as w:
        w.set_pose(np.zeros(48))
        state = w.save()
        runs = []
        for _ in range(2):
            w.restore(state)
            for i in range(120):
                w.drive(np.full(48, 0.2 * np.sin(i / 20)))
                w.step()
            runs.append(w.joint_state()[0])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_a_pose_set_on_a_body_of_both_joint_kinds_reads_back():
    """Spherical and revolute joints interleave in the cheetah; each joint must get its own kind of target."""
    from service.body.character import load

    cheetah = load("cheetah")
    pose = np.random.default_rng(2).uniform(cheetah.lower, cheetah.upper) * 0.5
    with World(cheetah) as w:
        assert {len(t) for t in w._joint_targets(pose)} == {1, 4}
        w.set_pose(pose)
        np.testing.assert_allclose(w.joint_state()[0], pose, atol=1e-6)
