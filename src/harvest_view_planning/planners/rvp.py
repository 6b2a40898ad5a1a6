"""An RVP-style baseline: ROI-based next-best-view planning on a probabilistic voxel map.

The idea of Zaenker et al. (2021), "Viewpoint planning for fruit size and position estimation"
(the paper's baseline RVP), rebuilt on this project's pieces:

1. **Map.** A dense log-odds voxel grid (1 cm by default) in ``base_link``, a cube centred on
   the first estimate of the fruit. Each depth image is fused by ray carving: voxels along a
   pixel's ray become more likely free, the voxel at the measured depth more likely occupied
   (pixels with no return carve free space up to ``max_range_m``).
2. **ROI.** Pixels of the fruit's colour (a hue window around the crop's nominal colour, as RVP
   segments red peppers) are projected with their depth; those near the current fruit estimate
   mark ROI voxels. The fruit of interest is the fruit-coloured blob nearest the image centre in
   the first view (every initial viewpoint is aimed at it); neighbouring fruits further than a
   gate radius are ignored.
3. **Candidates.** Camera poses on spheres around the ROI centre (several radii, directions in a
   cone around the current one) and around frontier voxels (unknown next to free) near the ROI,
   every one aimed at what it looks around.
4. **Expected information gain** by ray casting through the map from each candidate: the sum
   along every ray of ``T · u · w``, where ``u`` is 1 bit for a voxel never observed (the
   "unobserved voxel" gain of Delmerico et al. 2018) and 0 otherwise, ``T`` the probability
   that the ray gets that far (the product of ``1 - p_block`` of the voxels before it: an
   occupied voxel stops it, as OctoMap's ray casting does, a free one not at all, an unknown one
   with probability ``unknown_block_prob``), and ``w`` is 1 for voxels within the ROI neighbourhood and
   ``frontier_weight`` elsewhere. A voxel behind a wall gains nothing.
5. **Utility** = gain − λ · (camera travel + ρ · rotation); the best candidate whose whole path
   the IK can follow (as the MotionExecutor will demand) wins.
6. **Open-loop move** there along a smooth path at the motion limits (no perception while
   moving), then fuse the new image and plan again, until the ideal view or the budget of
   ``max_views`` planning iterations.

Its planning time counts: the episode runner adds a planner's computing time beyond the control
period to the time to the ideal view, as the paper counts RVP's planning and motion.

Uses no privileged information: the camera's images, its pose (tf / forward kinematics), the
joint angles, the robot model, the camera intrinsics and the crop's nominal fruit colour and size.
"""
from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from ..world.camera import Intrinsics, camera_config_intrinsics
from ..errors import ConfigError
from .expert import path_schedule, trackable
from ..common.geometry import invert_transform, look_at, rotation_angle, se3_exp, se3_log
from ..arm.motion import MotionLimits


@dataclass
class RvpConfig:
    voxel_m: float = 0.01
    map_size_m: float = 0.70  # edge of the map's cube
    max_range_m: float = 0.90  # free space carved along pixels with no return
    carve_stride: int = 2  # every n-th pixel carves free space (hits use every pixel)
    l_hit: float = 0.85
    l_miss: float = -0.4
    l_min: float = -2.0
    l_max: float = 3.5
    unknown_block_prob: float = 0.1  # an unknown voxel stops a gain ray with this probability
    roi_gate_factor: float = 1.4  # ROI pixels must lie within this many fruit sizes of the first estimate
    roi_weight_radius_factor: float = 1.5  # unknown voxels this near (in fruit sizes) the ROI count fully
    frontier_weight: float = 0.05
    hue_tolerance_deg: float = 14.0
    min_saturation: float = 0.35
    min_value: float = 0.12
    radii_m: tuple[float, ...] = (0.22, 0.28, 0.34)
    directions: int = 64  # on the sphere, before the cone
    cone_deg: float = 75.0
    frontier_targets: int = 3
    gain_rays: tuple[int, int] = (24, 18)
    distance_weight: float = 2.0  # λ: gain (bits per ray) per metre of camera travel
    rotation_weight_m_per_rad: float = 0.05  # ρ
    min_utility: float = 1e-3
    max_views: int = 50
    max_joint_travel_rad: float = 2.5
    speed_fraction: float = 0.95
    ramp_s: float = 0.3
    seed: int = 0
    work_width: int = 128  # images are fused at this size (larger ones, e.g. a RealSense's, are resized)
    work_height: int = 96

    def __post_init__(self):
        if self.work_width < 16 or self.work_height < 12:
            raise ConfigError(f"rvp work size must be at least 16x12, got {self.work_width}x{self.work_height}")
        if not 0.002 <= self.voxel_m <= 0.05:
            raise ConfigError(f"rvp voxel_m must be in [0.002, 0.05], got {self.voxel_m}")
        if self.map_size_m / self.voxel_m > 200:
            raise ConfigError(f"rvp map of {self.map_size_m} m at {self.voxel_m} m voxels is too large (> 200^3)")
        if not 0 <= self.unknown_block_prob < 1:
            raise ConfigError(f"rvp unknown_block_prob must be in [0, 1), got {self.unknown_block_prob}")
        if self.max_views < 1:
            raise ConfigError(f"rvp max_views must be >= 1, got {self.max_views}")
        self.radii_m = tuple(float(r) for r in self.radii_m)
        self.gain_rays = tuple(int(v) for v in self.gain_rays)


def scale_intrinsics(k: Intrinsics, width: int, height: int) -> Intrinsics:
    """The same camera seen through an image resized to ``width`` x ``height`` (ROS pixel
    convention: the centre of the top-left pixel is (0, 0))."""
    sx, sy = width / k.width, height / k.height
    return Intrinsics(width, height, k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5)


class VoxelMap:
    """Log-odds occupancy on a dense cube, plus ROI marks. ``observed`` tells unknown voxels
    (never touched by a ray) from ones that are uncertain after observation."""

    def __init__(self, centre: np.ndarray, config: RvpConfig | None = None):
        """A cube of ``config.map_size_m`` at ``config.voxel_m`` resolution centred on ``centre``."""
        self.config = config or RvpConfig()
        self.voxel_m = float(self.config.voxel_m)
        self.n = int(np.ceil(self.config.map_size_m / self.voxel_m))
        self.origin = np.asarray(centre, float) - 0.5 * self.n * self.voxel_m  # corner of voxel (0, 0, 0)
        shape = (self.n,) * 3
        self.log_odds = np.zeros(shape, np.float32)
        self.observed = np.zeros(shape, bool)
        self.roi = np.zeros(shape, bool)

    # ----------------------------------------------------------------- indexing
    def index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat indices of ``points`` (N, 3) and a mask of the ones inside the map."""
        ijk = np.floor((np.asarray(points, np.float32) - self.origin.astype(np.float32))
                       / np.float32(self.voxel_m)).astype(np.int32)
        n = self.n
        i, j, k = ijk[..., 0], ijk[..., 1], ijk[..., 2]
        inside = (i >= 0) & (i < n) & (j >= 0) & (j < n) & (k >= 0) & (k < n)
        flat = (i.astype(np.int64) * n + j) * n + k
        flat[~inside] = 0
        return flat, inside

    def centres(self, flat: np.ndarray) -> np.ndarray:
        i, j, k = np.unravel_index(flat, (self.n,) * 3)
        return self.origin + (np.stack([i, j, k], -1) + 0.5) * self.voxel_m

    @property
    def probability(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.log_odds))

    def occupied(self) -> np.ndarray:
        return self.observed & (self.log_odds > 0)

    def free(self) -> np.ndarray:
        return self.observed & (self.log_odds < 0)

    # ----------------------------------------------------------------- fusing
    def integrate(self, origin: np.ndarray, hits: np.ndarray, carve_ends: np.ndarray,
                  roi_hits: np.ndarray | None = None) -> None:
        """Fuse one view: rays from ``origin`` carve free space up to ``carve_ends`` (M, 3)
        (stopping one voxel short), ``hits`` (N, 3) raise occupancy, ``roi_hits`` mark ROI."""
        cfg = self.config
        lo = self.log_odds.reshape(-1)
        obs = self.observed.reshape(-1)
        free = np.zeros(lo.shape, bool)
        if len(carve_ends):
            vec = carve_ends - origin
            length = np.linalg.norm(vec, axis=1)
            step = 0.5 * self.voxel_m
            n_s = int(np.ceil(length.max() / step)) if len(length) else 0
            t = np.arange(n_s) * step  # (S,)
            keep = t[None, :] < (length[:, None] - self.voxel_m)  # stop short of the surface
            dirs = vec / np.maximum(length, 1e-9)[:, None]
            pts = origin + dirs[:, None, :] * t[None, :, None]  # (M, S, 3)
            flat, inside = self.index(pts)
            sel = keep & inside
            free[flat[sel]] = True
        hit = np.zeros(lo.shape, bool)
        if len(hits):
            flat, inside = self.index(hits)
            hit[flat[inside]] = True
        free &= ~hit  # a voxel both carved and hit in one view counts as hit
        lo[free] += cfg.l_miss
        lo[hit] += cfg.l_hit
        np.clip(lo, cfg.l_min, cfg.l_max, out=lo)
        obs[free | hit] = True
        if roi_hits is not None and len(roi_hits):
            flat, inside = self.index(roi_hits)
            self.roi.reshape(-1)[flat[inside]] = True

    # ----------------------------------------------------------------- gain
    def gain(self, origin: np.ndarray, directions: np.ndarray, max_range: float, weight_centre: np.ndarray,
             weight_radius: float, frontier_weight: float, unknown_block_prob: float) -> float:
        """Expected information gain (bits) of rays from ``origin`` along ``directions`` (R, 3),
        each up to ``max_range``: Σ T·u·w over the voxels they cross (see the module doc)."""
        step = self.voxel_m
        t = np.arange(1, int(np.ceil(max_range / step)) + 1) * step
        pts = origin + directions[:, None, :] * t[None, :, None]  # (R, S, 3)
        flat, inside = self.index(pts)
        lo = self.log_odds.reshape(-1)[flat]
        observed = self.observed.reshape(-1)[flat] & inside
        # Blocking: an occupied voxel stops the ray (as OctoMap's castRay), a free one lets it
        # through, an unknown one stops it with the prior; outside the map there is nothing to
        # hit or to learn.
        p_block = np.where(observed, (lo > 0).astype(np.float32), np.float32(unknown_block_prob)) * inside
        h = (~observed & inside).astype(np.float32)  # an unknown voxel is worth one bit
        off = pts - weight_centre
        w = np.where(np.einsum("rsk,rsk->rs", off, off) <= weight_radius ** 2, 1.0, frontier_weight)
        transmit = np.cumprod(1.0 - p_block, axis=1)
        transmit = np.concatenate([np.ones((len(directions), 1)), transmit[:, :-1]], axis=1)  # before this voxel
        return float(np.sum(transmit * h * w))

    def frontier(self) -> np.ndarray:
        """Flat indices of unknown voxels with an observed free face-neighbour."""
        free = self.free()
        unknown = ~self.observed
        near_free = np.zeros_like(free)
        for axis in range(3):
            for shift in (1, -1):
                near_free |= np.roll(free, shift, axis=axis)
        return np.flatnonzero(unknown & near_free)


# --------------------------------------------------------------------- the planner
def fruit_mask(rgb: np.ndarray, fruit_rgb, hue_tol_deg: float, min_s: float, min_v: float) -> np.ndarray:
    """Pixels whose hue is near the fruit's and that are saturated and bright enough."""
    import cv2
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2HSV).astype(np.float32)
    h_ref = colorsys.rgb_to_hsv(*fruit_rgb[:3])[0] * 360.0
    hue = hsv[..., 0] * 2.0  # OpenCV: 0..180
    dh = np.abs((hue - h_ref + 180.0) % 360.0 - 180.0)
    return (dh <= hue_tol_deg) & (hsv[..., 1] / 255.0 >= min_s) & (hsv[..., 2] / 255.0 >= min_v)


def backproject(depth: np.ndarray, k: Intrinsics, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit-depth ray directions (H', W', 3) in the optical frame and depths (H', W')."""
    h, w = depth.shape
    v, u = np.mgrid[0:h:stride, 0:w:stride]
    x = (u + 0.5 - k.cx) / k.fx  # pixel centres
    y = (v + 0.5 - k.cy) / k.fy
    rays = np.stack([x, y, np.ones_like(x)], -1)
    return rays, depth[::stride, ::stride]


@dataclass
class RvpMove:
    waypoints: list
    goal: np.ndarray
    start_step: int
    gain: float
    utility: float


class RvpPlanner:
    """The Planner protocol (reset / act / done) around the map and the viewpoint search."""

    name = "rvp"
    #: planner_node calls begin(kinematics, camera, crop, seed) before its first step
    needs_arm_model = True

    def __init__(self, config: RvpConfig | None = None, limits: MotionLimits | None = None,
                 control_rate_hz: float = 10.0):
        self.config = config or RvpConfig()
        self.limits = limits or MotionLimits()
        self.dt = 1.0 / control_rate_hz
        self._forget()

    # ----------------------------------------------------------------- Planner API
    def reset(self, sim, reset) -> None:
        """Keeps only what a real RVP is configured with: the robot's kinematics, the camera
        intrinsics, and the crop's nominal fruit colour and size (never the scene itself).
        ``reset(None, None)`` only forgets the last episode; :meth:`begin` must follow."""
        self._forget()
        if sim is not None:
            self.begin(sim.kinematics, camera_config_intrinsics(sim.config.camera, policy=True), reset.scene.crop,
                       int(reset.scene.seed))

    def begin(self, kinematics, camera: Intrinsics, crop, episode_seed: int = 0) -> None:
        """Start an episode from what a real arm has (planner_node calls this): the arm's
        kinematics, the camera's intrinsics (camera_info; images of that size), the crop (a
        :class:`~harvest_view_planning.world.crops.CropSpec`: nominal colour and size) and a seed for
        the frontier sampling."""
        self._forget()
        self.kinematics = kinematics
        self.camera = camera
        self.intrinsics = scale_intrinsics(camera, self.config.work_width, self.config.work_height)
        self.fruit_rgb = crop.rgb
        self.fruit_size_m = max(crop.radius_m, 0.5 * crop.length_m)
        self.rng = np.random.default_rng([self.config.seed, int(episode_seed)])
        self._ready = True

    def _forget(self) -> None:
        """Drop the last episode's map, move and ROI; act() refuses until begin()."""
        self._ready = False
        self.map: VoxelMap | None = None
        self.move: RvpMove | None = None
        self.views = 0
        self.stopped = False
        self.roi_centre = None
        self.roi_anchor = None
        self.history = []

    def act(self, obs) -> np.ndarray:
        if self.stopped:
            return np.zeros(6)
        if not self._ready:
            raise ValueError("the RVP planner was not started: reset() with the simulator, or begin()")
        if obs.camera_pose is None or obs.joints is None:
            raise ValueError("the RVP planner needs the camera pose and the joint angles in each observation")
        current = obs.camera_pose
        if self.move is not None and not obs.last_action_ok:
            self.move = None  # the arm refused a step: look and plan again from here
        if self.move is not None:
            k = obs.step - self.move.start_step
            if k < len(self.move.waypoints):
                return se3_log(invert_transform(current) @ self.move.waypoints[k]) / self.dt
            self.move = None  # arrived: the open-loop move is over
        # Perceive, then plan the next viewpoint.
        self.integrate(*self._work_images(obs.rgb, obs.depth), current)
        if self.views >= self.config.max_views:
            self.stopped = True
            return np.zeros(6)
        self.views += 1
        self.move = self.plan(current, obs.joints, obs.step + 1)
        if self.move is None:
            self.stopped = True
            return np.zeros(6)
        return se3_log(invert_transform(current) @ self.move.waypoints[0]) / self.dt

    def done(self) -> bool:
        return self.stopped

    def _work_images(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam, k = self.camera, self.intrinsics
        if rgb.shape[:2] != (cam.height, cam.width) or depth.shape[:2] != (cam.height, cam.width):
            raise ValueError(f"the RVP planner was started for {cam.width}x{cam.height} images, got "
                             f"{rgb.shape[1]}x{rgb.shape[0]} colour and {depth.shape[1]}x{depth.shape[0]} depth")
        from ..common.images import resize_rgbd
        return resize_rgbd(rgb, depth, k.width, k.height)

    # ----------------------------------------------------------------- perception
    def integrate(self, rgb: np.ndarray, depth: np.ndarray, t_base_cam: np.ndarray) -> None:
        cfg = self.config
        k = self.intrinsics
        rays, d = backproject(depth, k)
        valid = np.isfinite(d) & (d > 0.05) & (d < cfg.max_range_m)
        pts_cam = rays * np.where(valid, d, 0.0)[..., None]
        r, t = t_base_cam[:3, :3], t_base_cam[:3, 3]
        pts = pts_cam @ r.T + t
        fruit = fruit_mask(rgb, self.fruit_rgb, cfg.hue_tolerance_deg, cfg.min_saturation, cfg.min_value) & valid
        if self.roi_centre is None:
            self.roi_centre = self._first_roi(fruit, pts, d, valid, t_base_cam)
            self.roi_anchor = self.roi_centre.copy()
        if self.map is None:
            self.map = VoxelMap(self.roi_centre, cfg)
        # The gate stays where the fruit was first found, so the ROI cannot creep onto a neighbour.
        gate = cfg.roi_gate_factor * self.fruit_size_m
        roi_pts = pts[fruit]
        roi_pts = roi_pts[np.linalg.norm(roi_pts - self.roi_anchor, axis=1) <= gate]
        s = cfg.carve_stride
        unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        carve_len = np.where(valid, d * np.linalg.norm(rays, axis=-1), cfg.max_range_m)[::s, ::s]
        carve_ends = (unit[::s, ::s] * carve_len[..., None]) @ r.T + t
        self.map.integrate(t, pts[valid], carve_ends.reshape(-1, 3), roi_pts)
        roi_flat = np.flatnonzero(self.map.roi & self.map.occupied())
        if len(roi_flat):
            # The fruit's centre lies behind its visible surface: push the mean of the ROI
            # voxels away from the cameras that saw it by a fruit radius.
            surface = self.map.centres(roi_flat).mean(axis=0)
            away = surface - t
            self.roi_centre = surface + 0.6 * self.fruit_size_m * away / max(np.linalg.norm(away), 1e-9)

    def _first_roi(self, fruit, pts, d, valid, t_base_cam) -> np.ndarray:
        """The fruit-coloured blob nearest the image centre; without one, a point just behind
        whatever the optical axis hits (the initial views are aimed at the fruit)."""
        import cv2
        h, w = fruit.shape
        if fruit.any():
            n, labels, stats, cent = cv2.connectedComponentsWithStats(fruit.astype(np.uint8), connectivity=8)
            # The blob with a pixel nearest the image centre, however small: the target is
            # mostly hidden, while unoccluded neighbours are big.
            v, u = np.mgrid[0:h, 0:w]
            dist = np.hypot(u + 0.5 - w / 2, v + 0.5 - h / 2)
            best, best_cost = None, np.inf
            for i in range(1, n):
                if stats[i, cv2.CC_STAT_AREA] < 2:
                    continue
                cost = float(dist[labels == i].min())
                if cost < best_cost:
                    best, best_cost = i, cost
            if best is not None:
                sel = (labels == best) & valid
                if sel.any():
                    surface = pts[sel].mean(axis=0)
                    away = surface - t_base_cam[:3, 3]
                    return surface + 0.6 * self.fruit_size_m * away / np.linalg.norm(away)
        centre = valid[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3]
        z = float(np.nanmedian(np.where(centre, d[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3], np.nan))) \
            if centre.any() else 0.3
        return t_base_cam[:3, :3] @ np.array([0.0, 0.0, z + 2 * self.fruit_size_m]) + t_base_cam[:3, 3]

    # ----------------------------------------------------------------- planning
    def candidate_rays(self) -> np.ndarray:
        k = self.intrinsics
        nu, nv = self.config.gain_rays
        u = (np.arange(nu) + 0.5) / nu * k.width
        v = (np.arange(nv) + 0.5) / nv * k.height
        uu, vv = np.meshgrid(u, v)
        rays = np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy, np.ones_like(uu)], -1).reshape(-1, 3)
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def candidates(self, current: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(camera pose, the point it looks at) around the ROI centre and frontier voxels."""
        cfg = self.config
        targets = [self.roi_centre]
        frontier = self.map.frontier()
        if len(frontier) and cfg.frontier_targets > 0:
            pts = self.map.centres(frontier)
            near = pts[np.linalg.norm(pts - self.roi_centre, axis=1) <= 2 * cfg.roi_weight_radius_factor * self.fruit_size_m]
            if len(near):
                pick = self.rng.choice(len(near), size=min(cfg.frontier_targets, len(near)), replace=False)
                targets += [near[i] for i in pick]
        n = cfg.directions
        i = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * i / n)
        theta = np.pi * (1 + 5 ** 0.5) * i
        sphere = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], -1)
        out = []
        for target in targets:
            d0 = current[:3, 3] - target
            d0 /= np.linalg.norm(d0)
            dirs = sphere[sphere @ d0 >= np.cos(np.radians(cfg.cone_deg))]
            for d in dirs:
                for r in cfg.radii_m:
                    out.append((look_at(target + r * d, target), target))
        return out

    def plan(self, current: np.ndarray, joints: np.ndarray, start_step: int) -> RvpMove | None:
        cfg = self.config
        rays_cam = self.candidate_rays()
        weight_r = cfg.roi_weight_radius_factor * self.fruit_size_m
        scored = []
        for pose, target in self.candidates(current):
            reach = np.linalg.norm(target - pose[:3, 3]) + weight_r
            g = self.map.gain(pose[:3, 3], rays_cam @ pose[:3, :3].T, reach, self.roi_centre, weight_r,
                              cfg.frontier_weight, cfg.unknown_block_prob) / len(rays_cam)
            travel = np.linalg.norm(pose[:3, 3] - current[:3, 3]) + \
                cfg.rotation_weight_m_per_rad * rotation_angle(current[:3, :3].T @ pose[:3, :3])
            scored.append((g - cfg.distance_weight * travel, g, pose))
        scored.sort(key=lambda s: -s[0])
        for utility, g, pose in scored[:40]:
            if utility < cfg.min_utility:
                break
            ik = self.kinematics.ik(pose, joints)
            if not ik.success or np.max(np.abs(ik.joints - joints)) > cfg.max_joint_travel_rad:
                continue
            path = self._path(current, pose)
            if trackable(self.kinematics, path, joints, self.limits):
                self.history.append({"gain": g, "utility": utility, "goal": pose[:3, 3].tolist()})
                return RvpMove(path, pose, start_step, g, utility)
        return None

    def _path(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Straight line for the position, geodesic for the orientation, smooth trapezoid in time."""
        travel = float(np.linalg.norm(goal[:3, 3] - start[:3, 3]))
        turn = rotation_angle(start[:3, :3].T @ goal[:3, :3])
        s_k = path_schedule(travel, turn, self.limits, self.config.speed_fraction, self.config.ramp_s, self.dt)
        xi = se3_log(invert_transform(start) @ goal)
        return [start @ se3_exp(s * xi) for s in s_k]
