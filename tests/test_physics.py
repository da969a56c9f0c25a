import numpy as np
import pybullet
import pytest

from service.physics import World, euler_from_quat, quat_from_euler, rotate


def test_quaternions_follow_pybullets_convention():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform(-1.2, 1.2, (20, 3)):
        q = pybullet.getQuaternionFromEuler([roll, pitch, yaw])
        np.testing.assert_allclose(quat_from_euler(roll, pitch, yaw), q, atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(q), [roll, pitch, yaw], atol=1e-9)
        m = np.array(pybullet.getMatrixFromQuaternion(q)).reshape(3, 3)
        np.testing.assert_allclose(rotate(q, np.array([0.3, -0.2, 0.5])), m @ [0.3, -0.2, 0.5], atol=1e-12)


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
