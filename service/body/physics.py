"""A pybullet world holding one character, each joint driven by pybullet's PD motor.

`World(character)` runs in DIRECT mode at a fixed time step (`DEFAULT_DT`, 240 Hz). Poses
are DOF vectors in the character's order (see `service.body.character`): spherical joints
take (roll, yaw, pitch) and are sent to pybullet as quaternions; torque limits are the
joints' `max_torque`. Why the position motor and `SOLVER_ITERATIONS`: docs/design/body.md.
"""

from __future__ import annotations

import os
import sys
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np


@contextmanager
def quiet_fds():
    """Silence what pybullet's C code prints (its build time, argv) on the process' stdout and stderr."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with quiet_fds():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from service.body.character import Character, to_urdf

DEFAULT_DT = 1.0 / 240.0
# fewer than pybullet's default 50, for speed; too few and the motors do not converge
# (docs/design/body.md, figures in BENCHMARKS.md)
SOLVER_ITERATIONS = 20


def quat_from_euler(roll, pitch, yaw) -> np.ndarray:
    """(…, 4) quaternions (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll), pybullet's convention."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def yaw_quat(yaw: float) -> np.ndarray:
    """`quat_from_euler(0, 0, yaw)` for one heading, without its general path."""
    half = np.float64(yaw) / 2
    return np.array([0.0, 0.0, np.sin(half), np.cos(half)])


def rotate_by_yaw(yaw_q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """`rotate(yaw_q, v)` for a heading quaternion (0, 0, sin, cos): its zero terms left out, the
    remaining operations in the same order (the same floats, up to the sign of a zero)."""
    s, w = float(yaw_q[2]), float(yaw_q[3])
    x, y = v[..., 0], v[..., 1]
    t1, t2 = -2 * (s * y), 2 * (s * x)
    out = np.empty(np.shape(v))
    out[..., 0] = x + w * t1 - s * t2
    out[..., 1] = y + w * t2 + s * t1
    out[..., 2] = v[..., 2]
    return out


def euler_from_quat(q) -> np.ndarray:
    """(…, 3) roll, pitch, yaw of quaternions (x, y, z, w); inverse of `quat_from_euler`."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross for (…, 3) vectors without its axis handling, which is slow on a dance step's small arrays."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1], axis=-1)


def rotate(q, v) -> np.ndarray:
    """Rotate vectors v (…, 3) by quaternions q (…, 4) (x, y, z, w)."""
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    if q.shape == (4,) and v.shape == (3,):
        return np.array(_rotate_one(*q.tolist(), *v.tolist()))
    u, w = q[..., :3], q[..., 3:4]
    t = 2 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _rotate_one(x, y, z, w, vx, vy, vz) -> tuple[float, float, float]:
    """`rotate` of one vector by one quaternion in plain floats, operation for operation the same
    (so bit for bit): a dance step rotates a handful of single vectors, where numpy's per-call
    overhead outweighs the arithmetic."""
    t1, t2, t3 = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * t1 + (y * t3 - z * t2), vy + w * t2 + (z * t1 - x * t3), vz + w * t3 + (x * t2 - y * t1))


@dataclass
class Contacts:
    links: set[str]

    def touches(self, names) -> bool:
        return any(n in self.links for n in names)


def direct_client() -> BulletClient:
    """A new pybullet client in DIRECT mode (no display), its start-up chatter silenced."""
    with quiet_fds():
        return BulletClient(connection_mode=pybullet.DIRECT)


class OwnsClient:
    """Disconnects its pybullet client when closed or when a `with` block ends."""

    client: BulletClient | None

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class World(OwnsClient):
    """One character on a ground plane, with state save/restore for cheap episode resets.

    Parameters
    ----------
    character : Character
        The body, loaded from the URDF `to_urdf` writes; its root starts `root_height`
        above the origin.
    dt : float
        Seconds per physics step (`DEFAULT_DT`, 240 Hz).
    solver_iterations : int, optional
        Constraint solver iterations per step; `SOLVER_ITERATIONS` by default.

    Attributes
    ----------
    client : BulletClient
        The world's own pybullet client, disconnected by `close` or at the end of a `with` block.
    time : float
        Seconds simulated since the last `set_pose` or `restore`.

    Notes
    -----
    `drive` sets PD targets (DOF vectors, clipped to the joint limits), `step` advances
    the simulation, `joint_state` and `link_frames` read it back.
    """

    def __init__(self, character: Character, dt: float = DEFAULT_DT, solver_iterations: int | None = None):
        self.character = character
        self.dt = dt
        self.client = direct_client()
        c = self.client
        c.setGravity(0, 0, -9.81)
        c.setPhysicsEngineParameter(fixedTimeStep=dt, numSolverIterations=solver_iterations or SOLVER_ITERATIONS)
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        self.plane = c.createMultiBody(0, plane)
        c.changeDynamics(self.plane, -1, lateralFriction=1.0)
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix=f"coactive-{character.name}-")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(to_urdf(character))
            self.body = c.loadURDF(
                path, [0, 0, character.root_height], flags=pybullet.URDF_MAINTAIN_LINK_ORDER
            )
        finally:
            os.unlink(path)
        by_joint = {}
        self.link_index = {character.root: -1}
        for i in range(c.getNumJoints(self.body)):
            info = c.getJointInfo(self.body, i)
            by_joint[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.joint_ids = [by_joint[j.name] for j in character.joints]
        self.link_ids = [self.link_index[l.name] for l in character.links]
        self._link_name = {v: k for k, v in self.link_index.items()}
        self._spherical = [j.type == "spherical" for j in character.joints]
        self._slices = character.dof_slices
        starts = np.array([s.start for s, sph in zip(self._slices, self._spherical) if sph], dtype=int)
        self._roll, self._yaw, self._pitch = starts, starts + 1, starts + 2
        self._sph_joints = [i for i, sph in enumerate(self._spherical) if sph]
        self._sph_dofs = np.stack([starts, starts + 1, starts + 2], axis=1) if len(starts) else starts
        self._rev_joints = [i for i, sph in enumerate(self._spherical) if not sph]
        self._rev_dofs = [self._slices[i].start for i in self._rev_joints]
        # joint i's target in a row of spherical quaternions followed by revolute angles
        place = {j: k for k, j in enumerate(self._sph_joints + self._rev_joints)}
        self._target_order = [place[i] for i in range(len(self._spherical))]
        self.kp = [j.kp for j in character.joints]
        self.kd = [j.kd for j in character.joints]
        self.forces = [[j.max_torque] * j.dof_count for j in character.joints]
        self.lower, self.upper = character.lower, character.upper
        for jid, sph in zip(self.joint_ids, self._spherical):
            # pybullet gives every joint a default velocity motor; free them so only our PD acts
            if sph:
                c.setJointMotorControlMultiDof(
                    self.body, jid, pybullet.POSITION_CONTROL, targetPosition=[0, 0, 0, 1],
                    positionGain=0, velocityGain=0, force=[0, 0, 0],
                )
            else:
                c.setJointMotorControl2(self.body, jid, pybullet.VELOCITY_CONTROL, force=0)
        self.forbidden = {self.link_index[n] for n in character.forbidden_ground_links}
        self.time = 0.0
        # bound once: BulletClient looks each method up and wraps it anew on every call
        self._step_simulation = c.stepSimulation
        self._motor_array = c.setJointMotorControlMultiDofArray
        self._link_states = c.getLinkStates
        self._base_velocity = c.getBaseVelocity

    def _joint_targets(self, pose: np.ndarray) -> list:
        """Per-joint pybullet targets: a quaternion for a spherical joint, an angle for a revolute one."""
        return self.joint_targets(np.asarray(pose, dtype=float)[None, :])[0]

    def joint_targets(self, poses: np.ndarray) -> list[list]:
        """`_joint_targets` of each row of poses (K, d) at once: one quaternion conversion for all K."""
        poses = np.clip(np.asarray(poses, dtype=float), self.lower, self.upper)
        quats = quat_from_euler(poses[:, self._roll], poses[:, self._pitch], poses[:, self._yaw]).tolist()
        angles = poses[:, self._rev_dofs].tolist()
        order = self._target_order
        return [[items[k] for k in order] for items in (q + [[v] for v in a] for q, a in zip(quats, angles))]

    def set_pose(self, pose: np.ndarray, velocity: np.ndarray | None = None, root_height: float | None = None) -> None:
        """Teleport the character to a pose at rest above the origin, lifted clear of the ground."""
        c = self.client
        targets = self._joint_targets(np.asarray(pose, dtype=float))
        vel = np.zeros(self.character.dof_count) if velocity is None else np.asarray(velocity, dtype=float)
        height = self.character.root_height if root_height is None else root_height
        c.resetBasePositionAndOrientation(self.body, [0, 0, height], [0, 0, 0, 1])
        c.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for jid, t, s, sph in zip(self.joint_ids, targets, self._slices, self._spherical):
            if sph:
                roll_v, yaw_v, pitch_v = vel[s]
                c.resetJointStateMultiDof(self.body, jid, t, targetVelocity=[roll_v, pitch_v, yaw_v])
            else:
                c.resetJointState(self.body, jid, t[0], float(vel[s][0]))
        lowest = min(c.getAABB(self.body, i)[0][2] for i in [-1] + self.joint_ids)
        if lowest < 0.001:
            c.resetBasePositionAndOrientation(self.body, [0, 0, height + 0.001 - lowest], [0, 0, 0, 1])
        self.time = 0.0

    def drive(self, pose: np.ndarray) -> None:
        """Set the PD targets (a DOF vector, clipped to the joint limits)."""
        self.drive_targets(self._joint_targets(pose))

    def drive_targets(self, targets: list) -> None:
        """Set the PD targets from per-joint pybullet targets, a row of `joint_targets`."""
        self._motor_array(
            self.body, self.joint_ids, pybullet.POSITION_CONTROL, targetPositions=targets,
            positionGains=self.kp, velocityGains=self.kd, forces=self.forces,
        )

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self._step_simulation()
        self.time += n * self.dt

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and angular velocities as DOF vectors."""
        states = self.client.getJointStatesMultiDof(self.body, self.joint_ids)
        angles = np.empty(self.character.dof_count)
        vels = np.empty(self.character.dof_count)
        if len(self._roll):
            sph = [states[i] for i in self._sph_joints]
            angles[self._sph_dofs] = euler_from_quat(np.array([st[0] for st in sph]))[:, [0, 2, 1]]
            vels[self._sph_dofs] = np.array([st[1] for st in sph])[:, [0, 2, 1]]
        for i, d in zip(self._rev_joints, self._rev_dofs):
            angles[d] = states[i][0][0]
            vels[d] = states[i][1][0]
        return angles, vels

    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (L, 3) and quaternions (L, 4) of the link frames, in character link order."""
        c = self.client
        base_pos, base_orn = c.getBasePositionAndOrientation(self.body)
        root = self.character.link(self.character.root)
        # pybullet reports the base at its centre of mass; the link frame sits `offset` behind it
        base_pos = np.array(base_pos) - rotate(np.array(base_orn), np.array(root.offset))
        states = c.getLinkStates(self.body, self.joint_ids, computeForwardKinematics=1)
        by_id = {jid: (s[4], s[5]) for jid, s in zip(self.joint_ids, states)}
        by_id[-1] = (base_pos, base_orn)
        pos = np.array([by_id[i][0] for i in self.link_ids], dtype=float)
        orn = np.array([by_id[i][1] for i in self.link_ids], dtype=float)
        return pos, orn

    def link_speeds(self) -> np.ndarray:
        """Linear speed (L,) of every link's centre of mass, the root first."""
        states = self._link_states(self.body, self.joint_ids, computeLinkVelocity=1)
        v = np.array([self._base_velocity(self.body)[0]] + [s[6] for s in states])
        return np.sqrt((v * v).sum(axis=1))

    def root_pose(self) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = self.client.getBasePositionAndOrientation(self.body)
        return np.array(pos), np.array(orn)

    def root_up(self) -> float:
        """World z component of the root's up axis: 1 upright, below 0 upside down."""
        return float(rotate(self.root_pose()[1], np.array([0.0, 0.0, 1.0]))[2])

    def ground_contacts(self) -> Contacts:
        pts = self.client.getContactPoints(self.body, self.plane)
        return Contacts({self._link_name[p[3]] for p in pts})

    def forbidden_contact(self) -> bool:
        return any(p[3] in self.forbidden for p in self.client.getContactPoints(self.body, self.plane))

    def forbidden_clearance(self, within: float) -> float:
        """Smallest gap (m) between a forbidden link and the ground, or `within` when all are farther."""
        gaps = [
            p[8]
            for link in self.forbidden
            for p in self.client.getClosestPoints(self.body, self.plane, within, linkIndexA=link)
        ]
        return min(gaps, default=within)

    def save(self) -> int:
        return self.client.saveState()

    def restore(self, state: int) -> None:
        self.client.restoreState(state)
        self.time = 0.0
