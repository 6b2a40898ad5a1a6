"""The scripted expert: privileged ground truth, small smooth motions, as a careful person.

From the current camera pose it searches nearby poses on spheres around the target (every
candidate re-aimed at the target), cheapest first by camera travel and rotation, and keeps the
first one that gives an ideal view, stays ideal a little further along the same direction (so
that the final view is not on a knife's edge), and is reachable with small joint motion. It
then orbits there along a smooth path (cosine-ramped trapezoid) at 10 Hz, every waypoint aimed at the target, with
the peak speed inside the motion limits, and sends closed-loop twists towards the next
waypoint. At the end of the path it holds still (zero action). An action the arm refused, or a
path that ends without an ideal view, triggers a new search from where the camera is.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError
from ..common.geometry import axis_angle_to_matrix, invert_transform, look_at, rotation_angle, se3_log
from ..arm.motion import MotionLimits


@dataclass
class ExpertConfig:
    max_cone_deg: float = 45.0  # first search: candidate directions within this angle of the current one
    wide_cone_deg: float = 100.0  # second, coarser search, when the first finds nothing
    ring_step_deg: float = 5.0
    azimuths: int = 16
    radius_offsets_m: tuple[float, ...] = (0.0, -0.04, 0.04)
    min_radius_m: float = 0.18
    max_radius_m: float = 0.50
    overshoot: float = 1.3  # the candidate this much further along must be ideal too
    rotation_weight_m_per_rad: float = 0.05
    max_joint_travel_rad: float = 2.5  # largest joint change to the goal (orbits of 50 deg need ~2 rad)
    speed_fraction: float = 0.95  # of the motion limits, on the profile's plateau
    ramp_s: float = 0.3  # smooth (cosine) acceleration and deceleration at each end of the path
    max_replans: int = 3
    # > 0: end the path deeper inside the ideal region than the first ideal candidate, this
    # fraction further along the same orbit (kept only when that pose is ideal and reachable too),
    # so that a learner that stops a little short still ends in an ideal view.
    goal_depth: float = 0.0
    # False: paths start at their plateau speed (a takeover from a moving policy: the first
    # labels then say "go on", not "brake and start again from rest")
    ramp_up: bool = True
    # True: the path follows the target as it moves (plants that move): every waypoint is shifted
    # by how far the target has moved since the path was planned, so the view the search chose
    # stays the view the camera gets. False: the path stays where the search put it, and a
    # moved target is met only by the search at the path's end (the demonstrations so far).
    track_target: bool = False
    # track_target: at the path's end, the gap to the moved goal is closed while it is wider than
    # this; within it the path's end is judged as the plain expert's is (an ideal view: hold; else
    # search again). Commands perturbed by DART noise never bring the camera within a millimetre,
    # so a closer tolerance would chase the goal for the whole episode and never search again.
    track_tolerance_m: float = 0.005

    def __post_init__(self):
        if not 0 < self.max_cone_deg <= self.wide_cone_deg <= 120:
            raise ConfigError(f"expert cones must satisfy 0 < max_cone_deg <= wide_cone_deg <= 120, got "
                              f"{self.max_cone_deg}, {self.wide_cone_deg}")
        if self.azimuths < 4 or self.ring_step_deg <= 0:
            raise ConfigError(f"expert azimuths must be >= 4 and ring_step_deg > 0, got {self.azimuths}, {self.ring_step_deg}")
        if not 0 <= self.goal_depth <= 1:
            raise ConfigError(f"goal_depth must be in [0, 1], got {self.goal_depth}")
        if not 0 < self.track_tolerance_m <= 0.05:
            raise ConfigError(f"track_tolerance_m must be in (0, 0.05] m, got {self.track_tolerance_m}")
        if not 0 < self.speed_fraction <= 1:
            raise ConfigError(f"speed_fraction must be in (0, 1], got {self.speed_fraction}")
        self.radius_offsets_m = tuple(float(v) for v in self.radius_offsets_m)


def smooth_trapezoid(duration_s: float, ramp_s: float, t: np.ndarray, ramp_up: bool = True) -> np.ndarray:
    """Path parameter in [0, 1] at times ``t``: velocity rises along a half cosine for
    ``ramp_s``, holds, and falls the same way (continuous acceleration, zero speed at both
    ends). Its plateau rate is 1 / (duration_s - ramp_s). Without ``ramp_up`` the path starts
    at its plateau speed (a camera already moving: a takeover from the policy) and only the
    end is ramped; the plateau rate is then 1 / (duration_s - ramp_s / 2)."""
    ramp = min(ramp_s, duration_s / 2)
    up_ramp = ramp if ramp_up else 0.0
    v = 1.0 / (duration_s - ramp / 2 - up_ramp / 2)  # plateau rate, so that the area is 1
    t = np.clip(np.asarray(t, float), 0.0, duration_s)
    out = np.empty_like(t)
    up = t < up_ramp
    down = t > duration_s - ramp
    mid = ~(up | down)
    # Ramp: v * (1 - cos(pi t / ramp)) / 2, integrated.
    if up_ramp > 0:
        out[up] = v * (t[up] / 2 - ramp / (2 * np.pi) * np.sin(np.pi * t[up] / ramp))
    out[mid] = v * (up_ramp / 2 + (t[mid] - up_ramp))
    tr = duration_s - t[down]
    out[down] = 1.0 - v * (tr / 2 - ramp / (2 * np.pi) * np.sin(np.pi * tr / ramp))
    return np.clip(out, 0.0, 1.0)


def slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    cos = float(np.clip(a @ b, -1.0, 1.0))
    ang = np.arccos(cos)
    if ang < 1e-9:
        return a.copy()
    return (np.sin((1 - s) * ang) * a + np.sin(s * ang) * b) / np.sin(ang)


def path_schedule(travel_m: float, turn_rad: float, limits: MotionLimits, speed_fraction: float, ramp_s: float,
                  dt: float, ramp_up: bool = True) -> np.ndarray:
    """Path parameters in (0, 1], one per control step, for a move of ``travel_m`` and
    ``turn_rad`` on a smooth trapezoid whose plateau is ``speed_fraction`` of the limits
    (``ramp_up`` false: starting at the plateau speed)."""
    plateau = max(travel_m / (limits.max_linear_speed_mps * speed_fraction),
                  turn_rad / (limits.max_angular_speed_rad_s * speed_fraction))
    duration = max(plateau + (ramp_s if ramp_up else ramp_s / 2), 2 * dt)
    n = int(np.ceil(duration / dt - 1e-9))
    return smooth_trapezoid(n * dt, ramp_s, dt * np.arange(1, n + 1), ramp_up)


def orbit_travel(d0: np.ndarray, r0: float, d1: np.ndarray, r1: float) -> float:
    """Path length of the camera centre on the orbit from direction ``d0`` (unit, from the target)
    at radius ``r0`` to ``d1`` at ``r1``: arc plus radial change (the chord overestimates neither by
    much at these angles)."""
    return max(r0, r1) * np.arccos(np.clip(d0 @ d1, -1, 1)) + abs(r1 - r0)


def orbit_pose(target: np.ndarray, d0: np.ndarray, r0: float, d1: np.ndarray, r1: float, s: float) -> np.ndarray:
    """The camera a fraction ``s`` along that orbit, aimed at the target."""
    return look_at(target + (r0 + s * (r1 - r0)) * slerp(d0, d1, float(s)), target)


def trackable(kinematics, path, joints: np.ndarray, limits: MotionLimits) -> bool:
    """Every waypoint of ``path`` (base_link -> camera poses) solvable by ``kinematics`` from the
    previous one, starting at ``joints``, within the per-step swing bound with a margin (0.8 of
    ``limits.max_joint_step_rad``), as the MotionExecutor will demand."""
    q = np.asarray(joints, float)
    bound = 0.8 * limits.max_joint_step_rad
    for wp in path:
        res = kinematics.ik(wp, q, max_joint_step_rad=bound)
        if not res.success:
            return False
        q = res.joints
    return True


@dataclass
class ExpertPlan:
    start_step: int
    waypoints: list[np.ndarray]  # world -> camera poses, one per step after start_step
    goal: np.ndarray
    evaluated: int  # candidates whose visibility was rendered
    target: np.ndarray | None = None  # (3,) where the target was when the path was planned (world)


class ScriptedExpert:
    name = "expert"

    def __init__(self, config: ExpertConfig | None = None, limits: MotionLimits | None = None,
                 control_rate_hz: float = 10.0):
        self.config = config or ExpertConfig()
        self.limits = limits or MotionLimits()
        self.dt = 1.0 / control_rate_hz
        self.sim = None
        self.plan: ExpertPlan | None = None
        self.replans = 0
        self.failed = False
        self.evaluated = 0

    # ------------------------------------------------------------------ Planner API
    def reset(self, sim, reset) -> None:
        self.sim = sim
        self.replans = 0
        self.failed = False
        self.evaluated = 0
        self.plan = self._search(0)

    def has_plan(self, obs) -> bool:
        """Whether there is a path to follow at ``obs``: searched again first when the last action
        was refused or there is none; False when the expert has failed or finds none."""
        if self.failed:
            return False
        if self.plan is None or not obs.last_action_ok:
            self._replan(obs.step)
        return self.plan is not None

    def act(self, obs) -> np.ndarray:
        if not self.has_plan(obs):
            return np.zeros(6)
        k = obs.step - self.plan.start_step
        if k >= len(self.plan.waypoints):
            if self._drifted_from_goal():
                # the drift on top of the path met the speed limit: close the gap to the moved goal
                current = self.sim.camera_pose_world()
                return se3_log(invert_transform(current) @ self._followed(self.plan.goal)) / self.dt
            if self.sim.visibility().ideal_view:
                return np.zeros(6)
            self._replan(obs.step)  # the path ended short of an ideal view
            if self.plan is None:
                return np.zeros(6)
            k = 0
        current = self.sim.camera_pose_world()
        return se3_log(invert_transform(current) @ self._followed(self.plan.waypoints[k])) / self.dt

    def done(self) -> bool:
        if self.failed:
            return True
        return self.plan is not None and self.sim is not None and self.sim.visibility().ideal_view and \
            (self._at_end() or self._near_moved_goal())

    def plan_from_here(self, step: int, ramp_up: bool) -> ExpertPlan | None:
        """A fresh search from the camera's current pose (DAgger labelling): the plan, or None
        when no candidate qualifies. Does not count as a replan and never marks the expert as
        failed."""
        saved, failed = self.config, self.failed
        self.config = replace(saved, ramp_up=ramp_up)
        try:
            return self._search(step)
        finally:
            self.config, self.failed = saved, failed

    # ------------------------------------------------------------------ internals
    def _followed(self, pose: np.ndarray) -> np.ndarray:
        """``pose`` of the plan, moved as the target has since it was planned (track_target)."""
        shift = self._target_shift()
        if shift is None:
            return pose
        moved = pose.copy()
        moved[:3, 3] += shift
        return moved

    def _target_shift(self) -> np.ndarray | None:
        """How far the target has moved since the path was planned; None when the path does not
        follow it (no track_target, or no plan)."""
        if not self.config.track_target or self.plan is None or self.plan.target is None:
            return None
        return self.sim.world.scene.target_position - self.plan.target

    def _fruit_moved(self) -> bool:
        """track_target: the target has moved since the path was planned (a fruit that stays put: never)."""
        shift = self._target_shift()
        return shift is not None and np.linalg.norm(shift) >= 1e-9

    def _goal_gap(self) -> float:
        """How far the camera is from the plan's goal (moved with the target under track_target), m."""
        return float(np.linalg.norm(self.sim.camera_pose_world()[:3, 3] - self._followed(self.plan.goal)[:3, 3]))

    def _drifted_from_goal(self) -> bool:
        """The fruit has moved and the camera is further than track_tolerance_m from the moved goal."""
        return self._fruit_moved() and self._goal_gap() > self.config.track_tolerance_m

    def _near_moved_goal(self) -> bool:
        """The fruit has moved and the camera is within track_tolerance_m of the moved goal: as far
        as the gap is closed (act), so as good as the path's end."""
        return self._fruit_moved() and self._goal_gap() <= self.config.track_tolerance_m

    def _at_end(self) -> bool:
        return self.plan is not None and self._goal_gap() < 1e-3

    def _replan(self, step: int) -> None:
        self.replans += 1
        if self.replans > self.config.max_replans:
            self.failed = True
            self.plan = None
            return
        self.plan = self._search(step)

    def _search(self, step: int) -> ExpertPlan | None:
        plan = self._search_cone(step, self.config.max_cone_deg, self.config.radius_offsets_m)
        if plan is None:
            wide = self.config.radius_offsets_m + (-0.08, 0.08)
            plan = self._search_cone(step, self.config.wide_cone_deg, wide, coarse=True)
        if plan is None:
            self.failed = True
        return plan

    def _candidates(self, d0: np.ndarray, r0: float, cone_deg: float, offsets,
                    coarse: bool = False) -> list[tuple[float, np.ndarray, float, float, np.ndarray]]:
        cfg = self.config
        ring_step = cfg.ring_step_deg * (2 if coarse else 1)
        n_az = max(4, cfg.azimuths * 3 // 4) if coarse else cfg.azimuths
        ref = np.cross(d0, [0.0, 0.0, 1.0])
        if np.linalg.norm(ref) < 1e-6:
            ref = np.cross(d0, [1.0, 0.0, 0.0])
        ref /= np.linalg.norm(ref)
        out = []
        alphas = np.arange(0.0, cone_deg + 1e-9, ring_step)
        for alpha in alphas:
            azs = [0.0] if alpha == 0 else np.linspace(0, 2 * np.pi, n_az, endpoint=False)
            for az in azs:
                axis = axis_angle_to_matrix(d0, az) @ ref
                rot = axis_angle_to_matrix(axis, np.radians(alpha))
                d = rot @ d0
                for dr in offsets:
                    r = float(np.clip(r0 + dr, cfg.min_radius_m, cfg.max_radius_m))
                    if alpha == 0 and abs(r - r0) < 1e-6:
                        continue
                    a = np.radians(alpha)
                    cost = r0 * a + abs(r - r0) + cfg.rotation_weight_m_per_rad * a
                    out.append((cost, d, r, alpha, axis))
        out.sort(key=lambda c: c[0])
        return out

    def _search_cone(self, step: int, cone_deg: float, offsets, coarse: bool = False) -> ExpertPlan | None:
        sim = self.sim
        world = sim.world
        target = world.scene.target_position
        start = sim.camera_pose_world()
        d0 = start[:3, 3] - target
        r0 = float(np.linalg.norm(d0))
        d0 /= r0
        t_bw = world.robot.base_from_world()
        cfg = self.config
        evaluated = 0
        for cost, d, r, alpha, axis in self._candidates(d0, r0, cone_deg, offsets, coarse):
            pose = look_at(target + r * d, target)
            evaluated += 1
            if not world.visibility(pose).ideal_view:
                continue
            # Robustness: a little further along the same direction must be ideal too.
            d_more = axis_angle_to_matrix(axis, np.radians(alpha * (cfg.overshoot - 1.0) + 1.0)) @ d
            r_more = r + (r - r0) * (cfg.overshoot - 1.0)
            evaluated += 1
            if not world.visibility(look_at(target + r_more * d_more, target)).ideal_view:
                continue
            if cfg.goal_depth > 0:
                d_deep = axis_angle_to_matrix(axis, np.radians(alpha * cfg.goal_depth)) @ d
                r_deep = r + (r - r0) * cfg.goal_depth
                pose_deep = look_at(target + r_deep * d_deep, target)
                evaluated += 1
                if world.visibility(pose_deep).ideal_view and self._reachable(pose_deep, t_bw):
                    pose, d, r = pose_deep, d_deep, r_deep
            if not self._reachable(pose, t_bw):
                continue
            path = self._path(start, target, d0, r0, d, r)
            if not trackable(self.sim.kinematics, (t_bw @ wp for wp in path), self.sim.joints, self.limits):
                continue  # passes too near a singularity: some step would swing the arm
            self.evaluated += evaluated
            return ExpertPlan(step, path, pose, evaluated, np.array(target, float))
        self.evaluated += evaluated
        return None

    def _reachable(self, pose: np.ndarray, t_bw: np.ndarray) -> bool:
        ik = self.sim.kinematics.ik(t_bw @ pose, self.sim.joints)
        return bool(ik.success and np.max(np.abs(ik.joints - self.sim.joints)) <= self.config.max_joint_travel_rad)

    def _path(self, start: np.ndarray, target: np.ndarray, d0, r0, d1, r1) -> list[np.ndarray]:
        """Orbit from the start to (d1, r1), re-aimed at the target all along, on a smooth
        trapezoidal schedule whose plateau speed is inside the motion limits."""
        goal = look_at(target + r1 * d1, target)
        travel = orbit_travel(d0, r0, d1, r1)
        turn = rotation_angle(start[:3, :3].T @ goal[:3, :3])
        s_k = path_schedule(travel, turn, self.limits, self.config.speed_fraction, self.config.ramp_s, self.dt,
                            self.config.ramp_up)
        return [orbit_pose(target, d0, r0, d1, r1, s) for s in s_k]


class FeedbackExpert:
    """The scripted expert as a feedback law of the current state (``hvp collect --expert
    feedback``): its command at every step is a function of where the camera is now, how fast it
    moved last step and the goal, not of a path planned at the start and of the time since.

    The goal is the expert's search's (from the episode's first pose; searched again after a
    refused action, or when the camera is at the goal and the view is not ideal), moved with the
    target when the target moves. Each step the camera heads along the orbit from its current
    pose to the goal (re-aimed at the target, as the expert's paths are) at a normalised speed
    ``u = min(1, u_last + dt / ramp_s, u_brake(T))``: ``u_last`` is the speed of the motion last
    executed (the pose change Δp a learner observes), ``T`` the time the rest of the orbit takes at
    the plateau speed (``speed_fraction`` of the limits) and ``u_brake`` the fastest speed from
    which the camera still stops there shedding ``dt / ramp_s`` a step; so it ramps up from rest,
    cruises and brakes onto the goal as the path expert's profile does. At the goal (``T`` within
    one step) it holds still when the view is ideal.

    Under DART noise the path expert pulls the camera back to the waypoint the clock says, a
    correction that depends on the episode's first pose and on time, neither of which the frame in
    view shows; this expert's label depends only on the current view's geometry and Δp."""

    name = "expert"

    def __init__(self, expert: ScriptedExpert):
        self.expert = expert
        self.limits, self.dt = expert.limits, expert.dt
        self.accel = self.dt / expert.config.ramp_s  # normalised speed gained or shed per step
        # at the goal: within one step at the plateau speed (9.5 mm, 2.7 deg). DART noise of scale
        # 1.5 moves the camera about 5 mm and 2 deg a step: half that tolerance kept it chasing the
        # goal to the end of the episode.
        self.at_goal_s = self.dt
        self.sim = None

    def _braking_speed(self, remaining: float) -> float:
        """The fastest normalised speed from which steps shedding ``accel`` each still stop within
        ``remaining`` (plateau time): the largest u with u² / (2 accel) + u / 2 <= remaining / dt."""
        a = self.accel
        return float(a * (np.sqrt(0.25 + 2 * remaining / (a * self.dt)) - 0.5))

    def reset(self, sim, reset) -> None:
        self.expert.reset(sim, reset)
        self.sim = sim
        self.last_pose = sim.camera_pose_world()

    def _goal(self) -> np.ndarray:
        """The plan's goal, moved as the target has since it was planned."""
        plan = self.expert.plan
        goal = plan.goal.copy()
        goal[:3, 3] += self.sim.world.scene.target_position - plan.target
        return goal

    def _orbit(self, current: np.ndarray) -> tuple[tuple, float, bool]:
        """The orbit from ``current`` to the goal, ``((d0, r0, d1, r1), T, linear)``: directions
        from the target (unit) and radii, its plateau time ``T`` in s, and whether its translation
        rather than its rotation sets that time."""
        cfg, lim = self.expert.config, self.limits
        target, goal = self.sim.world.scene.target_position, self._goal()
        d0, d1 = current[:3, 3] - target, goal[:3, 3] - target
        r0, r1 = float(np.linalg.norm(d0)), float(np.linalg.norm(d1))
        orbit = (d0 / r0, r0, d1 / r1, r1)
        t_lin = orbit_travel(*orbit) / (lim.max_linear_speed_mps * cfg.speed_fraction)
        t_ang = rotation_angle(current[:3, :3].T @ goal[:3, :3]) / (lim.max_angular_speed_rad_s * cfg.speed_fraction)
        return orbit, max(t_lin, t_ang), t_lin >= t_ang

    def _last_speed(self, last: np.ndarray, current: np.ndarray, linear: bool) -> float:
        """The motion executed last step (``last`` to ``current``) as a fraction of the plateau
        speed, in [0, 1]: of the linear speed when translation sets the orbit's time, else of the
        angular speed."""
        moved = se3_log(invert_transform(last) @ current) / self.dt
        cfg, lim = self.expert.config, self.limits
        if linear:
            u = np.linalg.norm(moved[:3]) / (lim.max_linear_speed_mps * cfg.speed_fraction)
        else:
            u = np.linalg.norm(moved[3:]) / (lim.max_angular_speed_rad_s * cfg.speed_fraction)
        return float(min(1.0, u))

    def act(self, obs) -> np.ndarray:
        e = self.expert
        current = self.sim.camera_pose_world()
        last, self.last_pose = self.last_pose, current
        if not e.has_plan(obs):
            return np.zeros(6)
        orbit, remaining, linear = self._orbit(current)
        if remaining <= self.at_goal_s:
            if self.sim.visibility().ideal_view:
                return np.zeros(6)
            e._replan(obs.step)  # at the goal and the view is not ideal (the plant moved)
            if e.plan is None:
                return np.zeros(6)
            orbit, remaining, linear = self._orbit(current)
        u_last = self._last_speed(last, current, linear)
        u = min(1.0, u_last + self.accel, self._braking_speed(remaining))
        frac = min(1.0, u * self.dt / remaining)
        step_to = orbit_pose(self.sim.world.scene.target_position, *orbit, frac)
        return se3_log(invert_transform(current) @ step_to) / self.dt

    def done(self) -> bool:
        e = self.expert
        if e.failed:
            return True
        if e.plan is None or self.sim is None:
            return False
        return self._orbit(self.sim.camera_pose_world())[1] <= self.at_goal_s and \
            self.sim.visibility().ideal_view
