"""The simulator: one harvest world, the arm following joint trajectories, a simulated clock and
the scene's initial viewpoints. Used in-process by the episode runner and wrapped by sim_node."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SceneConfig, SimConfig
from .disturbance import Disturbance
from ..errors import SceneError, TrajectoryError
from ..arm.kinematics import Kinematics
from ..arm.robot import ARM_JOINTS, default_robot
from .scene import SceneSpec, generate_scene
from ..arm.trajectory import TrajectoryFollower, validate_trajectory
from .viewpoints import MAX_SCENE_ATTEMPTS, SceneCheck, Viewpoint, check_scene, generate_viewpoints, split_of
from .world import Frame, HarvestWorld, Visibility


@dataclass
class ResetResult:
    scene: SceneSpec
    check: SceneCheck
    viewpoint: Viewpoint | None
    n_viewpoints: int
    joints: np.ndarray
    visibility: Visibility

    def summary(self) -> dict:
        return {**self.scene.summary(), "split": split_of(self.scene.seed), "attempt": self.check.attempt,
                "viewpoint": None if self.viewpoint is None else self.viewpoint.index,
                "n_viewpoints": self.n_viewpoints, "visible_fraction": self.visibility.visible_fraction}


def build_scene(world: HarvestWorld, kin: Kinematics, seed: int, scene_config: SceneConfig,
                config: SimConfig) -> SceneCheck:
    """Generate and build the scene for ``seed``; re-draw (deterministically) while the probe
    lattice finds too few occluded or ideal views. Keeps the best draw if none passes."""
    best: tuple[int, SceneCheck, SceneSpec] | None = None
    for attempt in range(MAX_SCENE_ATTEMPTS):
        spec = generate_scene(seed, scene_config, config.viewpoints, attempt=attempt)
        world.build(spec)
        check = check_scene(world, kin, config.home_joints, config.viewpoints)
        if check.valid:
            return check
        score = min(check.occluded, check.ideal)
        if best is None or score > best[0]:
            best = (score, check, spec)
    _, check, spec = best
    world.build(spec)
    return check


class Simulator:
    def __init__(self, config: SimConfig | None = None):
        self.config = config or SimConfig()
        self.robot = default_robot()
        self.kinematics = Kinematics(self.robot)
        self.world = HarvestWorld(self.config.camera, self.config.visibility, self.robot)
        self.lower, self.upper = self.robot.limits()
        self.follower = TrajectoryFollower(np.array(self.config.home_joints), self.robot.velocity_limits())
        self.time_s = 0.0
        self.viewpoints: list[Viewpoint] = []
        self.check: SceneCheck | None = None
        self.disturbance: Disturbance | None = None
        self.episode_start_s = 0.0

    def close(self) -> None:
        self.world.close()

    # ----------------------------------------------------------------- scenes
    def reset(self, seed: int, scene_config: SceneConfig | None = None, viewpoint: int | None = 0,
              density: int | None = None, wrap_viewpoint: bool = False) -> ResetResult:
        """Build scene ``seed`` and put the arm at occluded viewpoint ``viewpoint`` (None: home).

        ``wrap_viewpoint`` takes the index modulo the scene's number of viewpoints (for loops over
        many scenes). Raises SceneError (the previous scene stays) for bad input.
        """
        scene_config = scene_config or self.config.scene
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise SceneError(f"seed must be a non-negative integer, got {seed!r}")
        if density is not None and not 1 <= density <= 2000:
            raise SceneError(f"density must be in 1..2000, got {density}")
        if viewpoint is not None and viewpoint < 0:
            raise SceneError(f"viewpoint index must be >= 0, got {viewpoint}")
        previous = (self.world.scene, self.viewpoints, self.check, self.follower.positions.copy())
        check = build_scene(self.world, self.kinematics, int(seed), scene_config, self.config)
        vps = generate_viewpoints(self.world, self.kinematics, self.config.home_joints, self.config.viewpoints, density,
                                  ideal_directions=check.ideal_directions)
        if wrap_viewpoint and viewpoint is not None and vps:
            viewpoint = viewpoint % len(vps)
        if viewpoint is not None and viewpoint >= len(vps):
            # Put the old scene back: a bad request must not lose the current one.
            old_scene, self.viewpoints, self.check, old_q = previous
            if old_scene is not None:
                self.world.build(old_scene)
                self.world.set_joints(old_q)
            raise SceneError(f"scene {seed} has {len(vps)} occluded initial viewpoints at density "
                             f"{density or self.config.viewpoints.density}; index {viewpoint} does not exist")
        self.viewpoints, self.check = vps, check
        vp = None if viewpoint is None else vps[viewpoint]
        joints = np.array(self.config.home_joints) if vp is None else vp.joints
        self.follower.reset(joints)
        self.world.set_joints(joints)
        self.disturbance = Disturbance(self.world.scene, scene_config.disturbance, scene_config.sway_amplitude_m,
                                       scene_config.target_offset_m, scene_config.offset_start_s)
        self.episode_start_s = self.time_s
        return ResetResult(self.world.scene, check, vp, len(vps), joints.copy(), self.world.visibility())

    # ----------------------------------------------------------------- control
    @property
    def joints(self) -> np.ndarray:
        return self.follower.positions.copy()

    def command(self, joint_names, points, elapsed_s: float = 0.0) -> None:
        """Follow a joint trajectory that started ``elapsed_s`` ago (0: now).

        An empty trajectory (no points) stops the arm where it is, as in ros_control's
        joint_trajectory_controller. An invalid one raises TrajectoryError after stopping the arm
        too: a camera among plants is safer still than on its previous course.
        """
        if not len(points):
            self.follower.stop()
            return
        try:
            trajectory = validate_trajectory(joint_names, points, self.lower, self.upper)
        except TrajectoryError:
            self.follower.stop()
            raise
        self.follower.set_trajectory(trajectory, elapsed_s)

    def step(self, dt: float | None = None) -> None:
        dt = self.config.physics_dt_s if dt is None else dt
        q = self.follower.step(dt)
        self.world.set_joints(q)
        self.world.step_physics()
        self.time_s += dt
        if self.disturbance is not None:  # plants that move (scene config's disturbance)
            self.disturbance.apply(self.world, self.time_s - self.episode_start_s)

    # ----------------------------------------------------------------- sensing
    def camera_pose_world(self) -> np.ndarray:
        """world -> camera optical frame (the simulator's frame; an Observation's ``camera_pose``
        is the same camera in base_link, as tf gives it on a real arm)."""
        return self.world.camera_pose_world()

    def render(self, policy_size: bool = False, segmentation: bool = False) -> Frame:
        cam = self.config.camera
        w, h = (cam.policy_width, cam.policy_height) if policy_size else (cam.width, cam.height)
        return self.world.render(self.camera_pose_world(), w, h, segmentation=segmentation)

    def visibility(self) -> Visibility:
        return self.world.visibility()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return ARM_JOINTS

