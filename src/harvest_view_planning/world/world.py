"""The harvest world in PyBullet (DIRECT mode, CPU TinyRenderer): scene bodies, the UR5e with
its camera, RGB-D rendering and the ground truth of the target's visibility.

Visibility is the definition of success used everywhere:

* ``visible_fraction`` = target pixels in the rendered view / pixels the target covers when
  rendered with every other object removed (a second PyBullet client holding the target only),
  both clipped to the image, at the ground-truth resolution;
* ``in_frame`` = every vertex of the target's mesh projects inside the image, at least
  ``margin_frac`` of the image size from the border, and in front of the camera;
* ``ideal_view`` = visible_fraction >= min_visible_fraction and in_frame and the target's
  centre within [min_distance_m, max_distance_m] of the camera.
"""
from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import asdict, dataclass

import numpy as np

from .. import URDF_PATH
from .camera import intrinsics, projection_matrix, view_matrix, zbuffer_to_depth
from .config import CameraConfig, VisibilityConfig
from ..errors import SceneError
from ..common.geometry import invert_transform
from ..arm.robot import ARM_JOINTS, CAMERA_FRAME, RobotModel, default_robot
from .scene import BodySpec, SceneSpec


@contextlib.contextmanager
def quiet_stdout():
    """PyBullet's C code prints to file descriptors 1 and 2 (its build time, a warning for each
    URDF link without inertia); silence both so that ``--json`` output on stdout stays one clean
    object and logs stay readable. PyBullet's real failures still raise Python exceptions."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with quiet_stdout():
    import pybullet as pb


@dataclass
class Frame:
    """One rendered camera frame."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres along the optical axis, NaN = no return
    segmentation: np.ndarray | None  # (H, W) int32 body ids, -1 background


@dataclass
class Visibility:
    visible_fraction: float
    in_frame: bool
    ideal_view: bool
    distance_m: float
    visible_pixels: int
    unoccluded_pixels: int

    def to_dict(self) -> dict:
        return asdict(self)


class HarvestWorld:
    """PyBullet world holding one scene and the arm. Call :meth:`build` with a SceneSpec."""

    def __init__(self, camera: CameraConfig | None = None, visibility: VisibilityConfig | None = None,
                 robot: RobotModel | None = None, load_robot: bool = True):
        self.camera = camera or CameraConfig()
        self.visibility_config = visibility or VisibilityConfig()
        self.robot = robot or default_robot()
        self._load_robot = load_robot
        with quiet_stdout():
            self._client = pb.connect(pb.DIRECT)  # the scene, rendered
            self._target_client = pb.connect(pb.DIRECT)  # the target alone, for visibility
            self._robot_client = pb.connect(pb.DIRECT)  # the arm, simulated but never rendered
        self.scene: SceneSpec | None = None
        self.body_ids: list[int] = []
        self.target_id = -1
        self._target_only_id = -1
        self.robot_id = -1
        self._joint_index: dict[str, int] = {}
        self._target_vertices: np.ndarray | None = None
        self.joints = np.zeros(len(ARM_JOINTS))

    # ----------------------------------------------------------------- lifetime
    def close(self) -> None:
        for c in (self._client, self._target_client, self._robot_client):
            with contextlib.suppress(Exception):
                pb.disconnect(c)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ----------------------------------------------------------------- building
    def build(self, scene: SceneSpec) -> None:
        c = self._client
        with quiet_stdout():
            pb.resetSimulation(physicsClientId=c)
            pb.resetSimulation(physicsClientId=self._target_client)
            pb.setGravity(0, 0, -9.81, physicsClientId=c)
            self.body_ids = [self._create_body(b, c) for b in scene.bodies]
            self._target_only_id = self._create_body(scene.target, self._target_client)
            if self._load_robot and self.robot_id < 0:
                # The arm lives in its own client: TinyRenderer would draw it (or its collision
                # shapes) into every view, and a candidate camera pose must be rendered without
                # the arm's current pose getting in the way. The camera cannot see its own arm.
                rc = self._robot_client
                pb.setGravity(0, 0, -9.81, physicsClientId=rc)
                self.robot_id = pb.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=rc)
                self._joint_index = {}
                for i in range(pb.getNumJoints(self.robot_id, physicsClientId=rc)):
                    info = pb.getJointInfo(self.robot_id, i, physicsClientId=rc)
                    self._joint_index[info[1].decode()] = i
        self.target_id = self.body_ids[scene.target_index]
        self._target_vertices = scene.target_vertices_world()
        self.scene = scene
        self.set_joints(self.joints)

    @staticmethod
    def _create_body(b: BodySpec, client: int) -> int:
        kw = dict(rgbaColor=list(b.rgba), physicsClientId=client)
        if b.shape == "mesh":
            vs = pb.createVisualShape(pb.GEOM_MESH, vertices=b.mesh.vertices.tolist(),
                                      indices=b.mesh.indices.reshape(-1).astype(int).tolist(),
                                      normals=b.mesh.normals.tolist(), **kw)
        elif b.shape == "cylinder":
            vs = pb.createVisualShape(pb.GEOM_CYLINDER, radius=b.radius, length=b.length, **kw)
        elif b.shape == "box":
            vs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=list(b.half_extents), **kw)
        elif b.shape == "sphere":
            vs = pb.createVisualShape(pb.GEOM_SPHERE, radius=b.radius, **kw)
        else:
            raise SceneError(f"unknown body shape {b.shape!r}")
        if vs < 0:
            raise SceneError(f"PyBullet could not create the visual shape of a {b.kind} ({b.shape})")
        return pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vs,
                                  basePosition=b.position.tolist(), baseOrientation=b.orientation.tolist(),
                                  physicsClientId=client)

    def move_body(self, index: int, position: np.ndarray) -> None:
        """Move scene body ``index`` (orientation kept) in the rendered world; the target also in
        its own visibility client, and the ground truth follows it (a disturbance)."""
        scene = self._require_scene()
        body = scene.bodies[index]
        body.position = np.asarray(position, dtype=float).copy()
        pb.resetBasePositionAndOrientation(self.body_ids[index], body.position.tolist(), body.orientation.tolist(),
                                           physicsClientId=self._client)
        if index == scene.target_index:
            pb.resetBasePositionAndOrientation(self._target_only_id, body.position.tolist(), body.orientation.tolist(),
                                               physicsClientId=self._target_client)
            self._target_vertices = scene.target_vertices_world()

    # ----------------------------------------------------------------- the arm
    def set_joints(self, q: np.ndarray) -> None:
        """Place the arm (kinematically) at joint positions ``q`` (ARM_JOINTS order)."""
        self.joints = np.asarray(q, dtype=float).copy()
        if self.robot_id >= 0:
            for name, value in zip(ARM_JOINTS, self.joints):
                pb.resetJointState(self.robot_id, self._joint_index[name], float(value), physicsClientId=self._robot_client)

    def camera_pose_world(self, q: np.ndarray | None = None) -> np.ndarray:
        """world -> camera_color_optical_frame (4x4) from the URDF's forward kinematics."""
        return self.robot.fk(self.joints if q is None else q, CAMERA_FRAME, base="world")

    def step_physics(self) -> None:
        pb.stepSimulation(physicsClientId=self._robot_client)

    # ----------------------------------------------------------------- rendering
    def _require_scene(self) -> SceneSpec:
        if self.scene is None:
            raise SceneError("no scene built yet: call build() first")
        return self.scene

    def render(self, t_world_cam: np.ndarray, width: int | None = None, height: int | None = None,
               segmentation: bool = True, noise_rng: np.random.Generator | None = None) -> Frame:
        """RGB-D (+ segmentation) from an optical-frame pose in world."""
        scene = self._require_scene()
        cam = self.camera
        w, h = width or cam.width, height or cam.height
        light = scene.lighting
        flags = 0 if segmentation else pb.ER_NO_SEGMENTATION_MASK
        _, _, rgba, zbuf, seg = pb.getCameraImage(
            w, h, view_matrix(t_world_cam), projection_matrix(w, h, cam.vfov_deg, cam.near_m, cam.far_m),
            lightDirection=list(light.direction), lightColor=list(light.colour), lightDistance=3.0,
            shadow=int(light.shadows and cam.shadows), lightAmbientCoeff=light.ambient,
            lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular,
            renderer=pb.ER_TINY_RENDERER, flags=flags, physicsClientId=self._client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
        depth = zbuffer_to_depth(np.asarray(zbuf, dtype=np.float32).reshape(h, w), cam)
        if noise_rng is not None and cam.rgb_noise_std > 0:
            rgb = np.clip(rgb + noise_rng.normal(0, cam.rgb_noise_std, rgb.shape), 0, 255).astype(np.uint8)
        if noise_rng is not None and cam.depth_noise_std_m > 0:
            depth = depth + (noise_rng.normal(0, cam.depth_noise_std_m, depth.shape) * depth ** 2).astype(np.float32)
        segm = np.asarray(seg, dtype=np.int32).reshape(h, w) if segmentation else None
        return Frame(rgb=rgb, depth=depth, segmentation=segm)

    def _segmentation(self, client: int, t_world_cam: np.ndarray, w: int, h: int) -> np.ndarray:
        cam = self.camera
        _, _, _, _, seg = pb.getCameraImage(
            w, h, view_matrix(t_world_cam), projection_matrix(w, h, cam.vfov_deg, cam.near_m, cam.far_m),
            shadow=0, renderer=pb.ER_TINY_RENDERER, physicsClientId=client)
        return np.asarray(seg, dtype=np.int32).reshape(h, w)

    def visibility(self, t_world_cam: np.ndarray | None = None) -> Visibility:
        """Ground truth of the target's visibility from ``t_world_cam`` (default: the arm's camera)."""
        scene = self._require_scene()
        if t_world_cam is None:
            t_world_cam = self.camera_pose_world()
        vc = self.visibility_config
        w, h = vc.width, vc.height
        visible = int(np.count_nonzero(self._segmentation(self._client, t_world_cam, w, h) == self.target_id))
        unoccluded = int(np.count_nonzero(self._segmentation(self._target_client, t_world_cam, w, h) == self._target_only_id))
        fraction = visible / unoccluded if unoccluded > 0 else 0.0
        in_frame = self.target_in_frame(t_world_cam)
        distance = float(np.linalg.norm(scene.target_position - t_world_cam[:3, 3]))
        ideal = fraction >= vc.min_visible_fraction and in_frame and vc.min_distance_m <= distance <= vc.max_distance_m
        return Visibility(float(min(fraction, 1.0)), bool(in_frame), bool(ideal), distance, visible, unoccluded)

    def target_in_frame(self, t_world_cam: np.ndarray) -> bool:
        cam = self.camera
        t_cam_world = invert_transform(t_world_cam)
        pts = self._target_vertices @ t_cam_world[:3, :3].T + t_cam_world[:3, 3]
        if np.any(pts[:, 2] <= cam.near_m):
            return False
        k = intrinsics(cam.width, cam.height, cam.vfov_deg)
        uv = k.project(pts)
        mx, my = self.visibility_config.margin_frac * cam.width, self.visibility_config.margin_frac * cam.height
        return bool(np.all((uv[:, 0] >= mx - 0.5) & (uv[:, 0] <= cam.width - 0.5 - mx)
                           & (uv[:, 1] >= my - 0.5) & (uv[:, 1] <= cam.height - 0.5 - my)))
