"""Headless pictures of a character: link poses drawn by pybullet's software renderer.

`Scene` is a kinematic copy of the body (one visual-only pybullet body per link, placed
at the link frames `World.link_frames` and a USD clip record) with a fixed camera;
`iter_frames` and `render_frames` draw a recorded animation frame by frame, and
`follow_targets` gives a camera that follows the body. pybullet's TinyRenderer draws
the body on the CPU; the checkered ground and soft shadows are ray-cast in numpy
(docs/design/seeing.md says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from service.body.character import CAPSULE_RPY, Character, Link
from service.body.physics import OwnsClient, World, direct_client, pybullet

# a colour per link, cycled: warm for the body, readable against the blue checker
PALETTE = (
    (0.93, 0.55, 0.20), (0.85, 0.33, 0.25), (0.95, 0.75, 0.30), (0.70, 0.45, 0.65),
    (0.40, 0.70, 0.40), (0.90, 0.45, 0.55), (0.60, 0.60, 0.25), (0.80, 0.60, 0.45),
)
SKY = np.array([232, 236, 242], dtype=np.float32)
TILE_LIGHT = np.array([236, 236, 238], dtype=np.float32)
TILE_DARK = np.array([160, 180, 220], dtype=np.float32)


@dataclass(frozen=True)
class Camera:
    """Look at the target from `direction` (from the target towards the eye), far enough to frame the body."""

    direction: tuple[float, float, float] = (0.55, -0.75, 0.65)
    fov: float = 40.0  # degrees, vertical
    margin: float = 0.9  # the view's half-width over the body's radius


def rest_frames(character: Character) -> tuple[np.ndarray, np.ndarray]:
    """Link positions (L, 3) and quaternions (L, 4) of the character standing at rest."""
    with World(character) as world:
        world.set_pose(np.zeros(character.dof_count))
        return world.link_frames()


def link_reach(link: Link) -> float:
    """How far the link's geometry reaches from its frame."""
    return max(link.size) + float(np.linalg.norm(link.offset))


def body_radius(character: Character, positions: np.ndarray) -> float:
    """Radius of a sphere about the links' centroid that holds every link of one pose (L, 3)."""
    centre = positions.mean(axis=0)
    return float(max(np.linalg.norm(p - centre) + link_reach(l) for p, l in zip(positions, character.links)))


def tile_size(radius: float) -> float:
    """Checker tile edge: a round length (1, 2 or 5 times a power of ten) near a third of the body's radius."""
    wanted = max(radius, 1e-3) / 3
    candidates = [m * 10.0**e for e in range(math.floor(math.log10(wanted)) - 1, math.floor(math.log10(wanted)) + 2)
                  for m in (1, 2, 5)]
    return min(candidates, key=lambda c: abs(math.log(c / wanted)))


class Scene(OwnsClient):
    """A kinematic copy of `character` in its own pybullet client, and a camera of a fixed size."""

    def __init__(self, character: Character, width: int, height: int, camera: Camera = Camera(),
                 radius: float | None = None):
        if width < 8 or height < 8:
            raise ValueError(f"render size must be at least 8x8 pixels, got {width}x{height}")
        self.character = character
        self.width, self.height = int(width), int(height)
        self.camera = camera
        self.radius = radius if radius is not None else body_radius(character, rest_frames(character)[0])
        self.tile = tile_size(self.radius)
        self._shadow_size = np.array([0.6 * link_reach(l) for l in character.links])
        self.client = direct_client()
        self.bodies = [self._link_body(link, PALETTE[i % len(PALETTE)]) for i, link in enumerate(character.links)]
        self._positions = np.zeros((len(self.bodies), 3))
        aspect = self.width / self.height
        self.projection = self.client.computeProjectionMatrixFOV(
            fov=camera.fov, aspect=aspect, nearVal=0.02 * self.radius, farVal=50 * self.radius)
        half = math.tan(math.radians(camera.fov) / 2)
        self.distance = camera.margin * self.radius / (half * min(aspect, 1.0))
        # pixel centres on the image plane at unit distance, for the ground's rays
        self._sx = (2 * (np.arange(self.width) + 0.5) / self.width - 1) * half * aspect
        self._sy = (1 - 2 * (np.arange(self.height) + 0.5) / self.height) * half

    def _link_body(self, link: Link, colour) -> int:
        c = self.client
        rgba = [*colour, 1.0]
        if link.shape == "box":
            shape = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=[s / 2 for s in link.size],
                                        rgbaColor=rgba, visualFramePosition=link.offset)
        elif link.shape == "sphere":
            shape = c.createVisualShape(pybullet.GEOM_SPHERE, radius=link.size[0], rgbaColor=rgba,
                                        visualFramePosition=link.offset)
        else:  # pybullet capsules lie along z; turn them onto the link's axis
            rpy = CAPSULE_RPY[link.axis]
            shape = c.createVisualShape(pybullet.GEOM_CAPSULE, radius=link.size[0], length=link.size[1],
                                        rgbaColor=rgba, visualFramePosition=link.offset,
                                        visualFrameOrientation=c.getQuaternionFromEuler(rpy))
        return c.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, baseCollisionShapeIndex=-1)

    def pose(self, positions: np.ndarray, orientations: np.ndarray) -> None:
        """Place every link at its world frame: positions (L, 3), quaternions (L, 4) x, y, z, w."""
        self._positions = np.asarray(positions, dtype=float)
        for body, p, q in zip(self.bodies, self._positions, orientations):
            self.client.resetBasePositionAndOrientation(body, p.tolist(), list(q))

    def draw(self, target) -> np.ndarray:
        """(height, width, 3) uint8 image of the posed body over the ground, looking at `target`."""
        target = np.asarray(target, dtype=float)
        d = np.asarray(self.camera.direction, dtype=float)
        eye = target + self.distance * d / np.linalg.norm(d)
        view = self.client.computeViewMatrix(eye.tolist(), target.tolist(), [0, 0, 1])
        _, _, rgba, _, segmentation = self.client.getCameraImage(
            self.width, self.height, viewMatrix=view, projectionMatrix=self.projection,
            renderer=pybullet.ER_TINY_RENDERER, shadow=0, lightDirection=(0.4, -0.5, 1.0),
        )
        # the segmentation mask, not the depth buffer: far-away depth rounds to just under 1.0
        body = (np.asarray(segmentation) >= 0).reshape(self.height, self.width, 1)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[:, :, :3]
        return np.where(body, rgb, self._ground(eye, target))

    def _rays(self, eye: np.ndarray, target: np.ndarray):
        """Per pixel: where its ray meets the ground relative to the eye (x, y), the two tile colours there
        faded into the sky with distance, and the window of pixels near the target that shadows may darken.

        These depend only on the view direction and the eye's height, which stay the same
        while the camera follows the body, so they are computed once per height.
        """
        key = (round(float(eye[2] - target[2]), 9), round(float(eye[2]), 9))
        if getattr(self, "_ray_key", None) == key:
            return self._ray_cache
        forward = target - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rays = forward + self._sx[None, :, None] * right + self._sy[:, None, None] * up  # (H, W, 3)
        down = rays[..., 2] < -1e-6
        t = np.where(down, -eye[2] / np.where(down, rays[..., 2], -1.0), 0.0)
        fog = np.clip(t * np.linalg.norm(rays, axis=-1) / (60 * self.radius), 0, 1) ** 0.7
        fog[~down] = 1.0
        fog = fog[..., None]
        tiles = [(colour * (1 - fog) + SKY * fog).round().astype(np.uint8) for colour in (TILE_LIGHT, TILE_DARK)]
        dx, dy = t * rays[..., 0], t * rays[..., 1]
        near = down & ((dx + eye[0] - target[0]) ** 2 + (dy + eye[1] - target[1]) ** 2 < (2.5 * self.radius) ** 2)
        rows, cols = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
        window = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)) if len(rows) else None
        self._ray_key = key
        self._ray_cache = (dx.astype(np.float32), dy.astype(np.float32), tiles, (SKY * fog).astype(np.float32), window)
        return self._ray_cache

    def _ground(self, eye: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The checkered plane z = 0 seen from `eye`, fading into the sky far off, with soft link shadows."""
        dx, dy, (light_tile, dark_tile), sky, window = self._rays(eye, target)
        inv = np.float32(1 / self.tile)
        x, y = dx + np.float32(eye[0]), dy + np.float32(eye[1])
        dark = (np.floor(x * inv) + np.floor(y * inv)).astype(np.int32) & 1
        image = np.where(dark[..., None].astype(bool), dark_tile, light_tile)
        if window is not None:
            lit = self._light(x[window], y[window])[..., None]
            haze = sky[window]
            image[window] = ((image[window] - haze) * lit + haze).astype(np.uint8)
        return image

    def _light(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(H, W) share of light on the ground: darker under each link, softer and fainter the higher it is.

        Computed on every other pixel and row and repeated, since the shadows are soft.
        """
        gx, gy = x[::2, ::2], y[::2, ::2]
        light = np.ones(gx.shape, dtype=np.float32)
        for (px, py, pz), size in zip(self._positions, self._shadow_size):
            height = max(float(pz), 0.0)
            r2 = np.float32((size + 0.5 * height) ** 2)
            fall = np.maximum(1 - ((gx - np.float32(px)) ** 2 + (gy - np.float32(py)) ** 2) / r2, 0)
            light *= 1 - np.float32(0.4 / (1 + height / size)) * fall * fall
        return np.repeat(np.repeat(light, 2, axis=0), 2, axis=1)[: x.shape[0], : x.shape[1]]


def follow_targets(positions: np.ndarray, fps: float = 30.0, seconds: float = 1.0) -> np.ndarray:
    """(F, 3) camera targets that follow the links' centroid over the ground, smoothed over `seconds`.

    The height stays at the centroid's median so that the view does not bob (and the
    ground's rays are computed once).
    """
    centre = np.asarray(positions, dtype=float).mean(axis=1)
    if len(centre) > 1 and seconds > 0:
        centre = gaussian_filter1d(centre, sigma=seconds * fps / 2, axis=0, mode="nearest")
    centre[:, 2] = np.median(centre[:, 2]) if len(centre) else 0.0
    return centre


def iter_frames(character: Character, positions, orientations, width: int = 640, height: int = 360,
                targets=None, camera: Camera = Camera()):
    """Yield one (height, width, 3) uint8 image per frame of link poses (F, L, 3) and (F, L, 4).

    `targets` (F, 3) are the camera's look-at points, by default each frame's centroid
    at a fixed height. The framing is the body's size at rest, the same in every frame.
    """
    positions = np.asarray(positions, dtype=float)
    orientations = np.asarray(orientations, dtype=float)
    if positions.ndim != 3 or orientations.shape != (*positions.shape[:2], 4):
        raise ValueError(f"need positions (F, L, 3) and orientations (F, L, 4), got {positions.shape}, "
                         f"{orientations.shape}")
    if targets is None:
        targets = follow_targets(positions, seconds=0)
    with Scene(character, width, height, camera) as scene:
        for p, q, t in zip(positions, orientations, targets):
            scene.pose(p, q)
            yield scene.draw(t)


def render_frames(character: Character, positions, orientations, width: int = 640, height: int = 360,
                  targets=None, camera: Camera = Camera()) -> np.ndarray:
    """(F, height, width, 3) uint8 images of link poses; see `iter_frames`."""
    frames = list(iter_frames(character, positions, orientations, width, height, targets, camera))
    return np.stack(frames) if frames else np.zeros((0, height, width, 3), np.uint8)
