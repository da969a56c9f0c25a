import json
import os
import tempfile

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from service.motion.move_graph import (
    MoveFeatures,
    MoveGraph,
    build_move_graph,
    hull_area_volume,
    locomotion,
    move_features,
    velocity_profile,
)


def still_performance(t=100, d=6, links=4):
    """A body of `links` points spread along x that stays where it is."""
    link_positions = np.zeros((t, links, 3))
    link_positions[:, :, 0] = -0.1 * np.arange(links)
    link_positions[:, :, 1] = 0.02 * np.arange(links) % 0.03
    link_positions[:, :, 2] = 0.01 * (np.arange(links) % 2)
    return np.zeros((t, d)), link_positions, np.zeros((t, 3))


def features_of(velocities, dt=0.01, **kw):
    _, links, root = still_performance(len(velocities), velocities.shape[1])
    return move_features(velocities, links, root, np.array([1.0, 0, 0]), dt,
                         np.ones(velocities.shape[1], bool), **kw)


def test_constant_speed_gives_known_profile_and_energy():
    f = features_of(np.full((100, 6), 2.0), dt=0.01)
    np.testing.assert_allclose(f.velocity_profile, 2.0)
    assert len(f.velocity_profile) == 32
    assert f.energy == pytest.approx(2.0)  # 2 rad/s for 1 s


def test_joints_group_dofs_into_angular_speeds():
    v = np.tile([3.0, 4.0, 0.0, 1.0], (10, 1))
    np.testing.assert_allclose(velocity_profile(v, [slice(0, 3), slice(3, 4)]), 3.0)  # mean of |(3,4,0)|=5 and 1
    np.testing.assert_allclose(velocity_profile(v), 2.0)


def test_sinusoid_energy_is_four_amplitudes_per_period():
    amplitude, frequency, dt = 0.7, 2.0, 1e-3
    time = np.arange(0, 1 / frequency, dt)
    speed = amplitude * 2 * np.pi * frequency * np.cos(2 * np.pi * frequency * time)
    f = features_of(np.stack([speed] * 3, axis=1), dt=dt)
    assert f.energy == pytest.approx(4 * amplitude, rel=1e-3)
    assert f.velocity_profile[0] > f.velocity_profile[8]  # fastest through the middle pose, still at the extreme


def test_box_hull_area_and_volume():
    rng = np.random.default_rng(0)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 2) for z in (0, 3)], dtype=float)
    inside = rng.uniform([0, 0, 0], [1, 2, 3], size=(200, 3))
    area, volume = hull_area_volume(np.vstack([corners, inside]))
    assert volume == pytest.approx(6.0)
    assert area == pytest.approx(22.0)


@pytest.mark.parametrize("plane", ["ground", "wall"])
def test_flat_point_set_falls_back_to_twice_the_planar_hull(plane):
    rng = np.random.default_rng(1)
    uv = np.vstack([[[0, 0], [1, 0], [0, 1], [1, 1]], rng.uniform(0, 1, (50, 2))])
    pts = np.c_[uv, np.full(len(uv), 0.03)] if plane == "ground" else np.c_[uv[:, 0], np.full(len(uv), 0.5), uv[:, 1]]
    area, volume = hull_area_volume(pts)
    assert volume == 0.0
    assert area == pytest.approx(2.0)


def test_nearly_flat_hull_is_close_to_flat_fallback():
    rng = np.random.default_rng(2)
    uv = np.vstack([[[0, 0], [1, 0], [0, 1], [1, 1]], rng.uniform(0, 1, (50, 2))])
    thin = np.c_[uv, rng.uniform(0, 1e-3, len(uv))]
    area, volume = hull_area_volume(thin)
    assert 0 < volume < 1e-3
    assert area == pytest.approx(2.0, rel=0.01)


def test_degenerate_hulls_are_zero():
    assert hull_area_volume(np.zeros((10, 3))) == (0.0, 0.0)
    assert hull_area_volume(np.outer(np.linspace(0, 1, 10), [1, 2, 3])) == (0.0, 0.0)
    assert hull_area_volume(np.zeros((2, 3))) == (0.0, 0.0)


def test_locomotion_follows_the_initial_heading():
    forward = np.array([0.0, 1.0, 0.0])
    steps = np.linspace(0, 1, 50)[:, None]
    assert locomotion(steps * [0, 0.3, 0], forward, body_length=0.4) == "forward"
    assert locomotion(steps * [0, -0.3, 0], forward, body_length=0.4) == "backward"
    assert locomotion(steps * [0.3, 0.01, 0], forward, body_length=0.4) == "still"  # sideways is not forward
    assert locomotion(steps * [0, 0.3, 0], [0, 1, 0.5], body_length=0.4) == "forward"  # heading tilted up
    with pytest.raises(ValueError, match="horizontal"):
        locomotion(steps * [0, 0.3, 0], [0, 0, 1], body_length=0.4)


def test_move_features_locomotion_from_root_track():
    v, links, _ = still_performance()
    root = np.linspace([0, 0, 0.03], [0.2, 0, 0.03], len(v))
    f = move_features(v, links + root[:, None], root, np.array([1.0, 0, 0]), 0.01, np.ones(6, bool))
    assert f.locomotion == "forward"
    assert f.space_volume > 0 and f.space_area > 0


def test_bad_performances_are_rejected():
    v, links, root = still_performance()
    fwd, act = np.array([1.0, 0, 0]), np.ones(6, bool)
    with pytest.raises(ValueError, match="link_positions"):
        move_features(v, links[:-1], root, fwd, 0.01, act)
    with pytest.raises(ValueError, match="root_positions"):
        move_features(v, links, root[:, :2], fwd, 0.01, act)
    with pytest.raises(ValueError, match="active_dofs"):
        move_features(v, links, root, fwd, 0.01, act[:-1])
    with pytest.raises(ValueError, match="dt"):
        move_features(v, links, root, fwd, 0.0, act)
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        move_features(bad, links, root, fwd, 0.01, act)


def test_features_round_trip_through_json():
    f = features_of(np.random.default_rng(0).uniform(0, 3, (40, 6)))
    g = MoveFeatures.from_dict(json.loads(json.dumps(f.to_dict())))
    np.testing.assert_array_equal(g.velocity_profile, f.velocity_profile)
    np.testing.assert_array_equal(g.active_dofs, f.active_dofs)
    assert (g.energy, g.space_area, g.space_volume, g.locomotion) == (f.energy, f.space_area, f.space_volume, f.locomotion)
    with pytest.raises(ValueError, match="locomotion"):
        MoveFeatures(f.velocity_profile, 1.0, 1.0, 0.0, "sideways", f.active_dofs)


def is_connected(graph):
    return connected_components(csr_matrix(graph.adjacency()), directed=False)[0] == 1


def test_graph_is_symmetric_with_self_loops_and_connected(random_vocabulary):
    g = build_move_graph(random_vocabulary(60), k=3)
    a = g.adjacency()
    assert g.n == 60 and len(g.neighbours) == 60
    assert np.array_equal(a, a.T)
    assert a.diagonal().all()
    assert is_connected(g)
    for (i, j), why in g.edge_features.items():
        assert i < j and a[i, j] and why
        assert g.features_of(j, i) == why
    assert g.features_of(5, 5) == ("self",)
    off_diagonal = a & ~np.eye(60, dtype=bool)
    assert off_diagonal.sum() // 2 == len(g.edge_features)


def test_each_move_joins_its_nearest_in_energy(random_vocabulary):
    feats = random_vocabulary(30)
    g = build_move_graph(feats, k=2)
    energy = np.array([f.energy for f in feats])
    for i in range(30):
        nearest = np.argsort(np.abs(energy - energy[i]))[1]
        assert "energy" in g.features_of(i, nearest)


def test_locomotion_edges_join_only_the_same_kind(random_vocabulary):
    feats = random_vocabulary(40)
    g = build_move_graph(feats, k=3)
    for (i, j), why in g.edge_features.items():
        if "locomotion" in why:
            assert feats[i].locomotion == feats[j].locomotion


def test_far_apart_groups_are_bridged(random_vocabulary):
    calm = random_vocabulary(10, seed=1)
    wild = [MoveFeatures(f.velocity_profile * 100, f.energy * 100, f.space_area * 100, f.space_volume * 100,
                         f.locomotion, f.active_dofs) for f in random_vocabulary(10, seed=2)]
    g = build_move_graph(calm + wild, k=2, on=("energy",))
    assert is_connected(g)
    assert any("bridge" in why for why in g.edge_features.values())


def test_quantile_threshold_adds_edges(random_vocabulary):
    feats = random_vocabulary(30)
    sparse = build_move_graph(feats, k=1)
    dense = build_move_graph(feats, k=1, quantile=0.3)
    assert dense.adjacency().sum() > sparse.adjacency().sum()
    assert (dense.adjacency() | ~sparse.adjacency()).all()  # only adds


def test_graph_round_trip_and_small_cases(random_vocabulary):
    g = build_move_graph(random_vocabulary(12))
    h = MoveGraph.from_dict(json.loads(json.dumps(g.to_dict())))
    assert np.array_equal(g.adjacency(), h.adjacency()) and g.edge_features == h.edge_features
    one = build_move_graph(random_vocabulary(1))
    assert one.n == 1 and one.neighbours[0].tolist() == [0]
    with pytest.raises(ValueError, match="empty"):
        build_move_graph([])
    with pytest.raises(ValueError, match="graph features"):
        build_move_graph(random_vocabulary(3), on=("colour",))


def simulate_salamander(amplitude, seconds=1.0, dt=1 / 240):
    """Sway every joint's yaw sinusoidally once, with pybullet's stable PD; return move features."""
    import pybullet as p

    from service.body import character

    ch = character.load("salamander")
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=client)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client), physicsClientId=client)
        fd, path = tempfile.mkstemp(suffix=".urdf")
        with os.fdopen(fd, "w") as f:
            f.write(character.to_urdf(ch))
        try:
            body = p.loadURDF(path, [0, 0, ch.root_height + 0.005], flags=p.URDF_MAINTAIN_LINK_ORDER,
                              physicsClientId=client)
        finally:
            os.unlink(path)
        joints = list(range(p.getNumJoints(body, physicsClientId=client)))
        assert len(joints) == len(ch.joints) == 16
        for j in joints:
            p.setJointMotorControlMultiDof(body, j, p.POSITION_CONTROL, targetPosition=[0, 0, 0, 1],
                                           positionGain=0, velocityGain=0, force=[0, 0, 0], physicsClientId=client)
        kp, kd = [j.kp for j in ch.joints], [j.kd for j in ch.joints]
        forces = [[j.max_torque] * 3 for j in ch.joints]
        _, start_orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
        forward = np.array(p.getMatrixFromQuaternion(start_orn)).reshape(3, 3)[:, 0]
        velocities, links, root = [], [], []
        for step in range(int(round(seconds / dt))):
            yaw = amplitude * np.sin(2 * np.pi * step * dt / seconds)
            targets = [p.getQuaternionFromEuler([0, 0, yaw])] * len(joints)
            p.setJointMotorControlMultiDofArray(body, joints, p.STABLE_PD_CONTROL, targetPositions=targets,
                                                positionGains=kp, velocityGains=kd, forces=forces,
                                                physicsClientId=client)
            p.stepSimulation(physicsClientId=client)
            states = p.getJointStatesMultiDof(body, joints, physicsClientId=client)
            velocities.append(np.concatenate([s[1] for s in states]))
            base, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
            frames = p.getLinkStates(body, joints, physicsClientId=client)
            links.append([base] + [s[4] for s in frames])
            root.append(base)
    finally:
        p.disconnect(client)
    active = np.zeros(ch.dof_count, bool)
    active[1::3] = True  # (roll, yaw, pitch) per joint
    return move_features(np.array(velocities), np.array(links), np.array(root), forward, dt, active,
                         joints=ch.dof_slices)


def test_features_of_a_simulated_salamander():
    small, big = simulate_salamander(0.1), simulate_salamander(0.8)
    for f in (small, big):
        assert np.isfinite(f.velocity_profile).all() and len(f.velocity_profile) == 32
        assert np.isfinite([f.energy, f.space_area, f.space_volume]).all()
        assert f.space_area > 0 and f.space_volume >= 0
        assert f.locomotion in ("forward", "backward", "still")
        assert f.active_dofs.sum() == 16
    assert big.energy > small.energy
    assert big.space_area > small.space_area
