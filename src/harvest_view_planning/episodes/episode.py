"""The episode runner: world -> planner -> kinematics, step by step, in simulated time.

One runner serves every planner (expert, ACT, RVP-style, random, teleop replays) in-process;
the ROS graph wires the same core objects (Simulator, MotionExecutor, the planner) through
topics. A step is: observe (policy-size RGB-D, the pose change Δp since the last step, the
ground truth), stop if the view is ideal, ask the planner for a twist, execute it through the
:class:`~harvest_view_planning.arm.motion.MotionExecutor` (speed limits, IK, swing rejection) and
advance the simulator by one control period.

Two outcomes per episode: *reached* (``success``, the paper's figure: an ideal view within the
step budget, at the first ideal step) and *stopped at ideal* (the planner itself declared it was
done and the view then was ideal: what counts on a real arm, where nothing else ends an episode).
With ``stop_on_success`` the episode ends at the first ideal step (collection, the RVP-style
baseline); without it, it runs on until the planner stops or the budget ends, so both are judged.

Time to the ideal view is simulated seconds from the first command to the first ideal step;
a planner's own computing time (the CPU time of its step, so that the load of the machine does
not change the figure) is added when it exceeds the control period.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..world.config import SceneConfig, SimConfig
from ..errors import ConfigError
from ..arm.motion import MotionExecutor, ViewCommand, delta_pose
from ..arm.robot import ARM_JOINTS
from ..world.sim import ResetResult, Simulator
from ..world.viewpoints import split_of


@dataclass
class Observation:
    rgb: np.ndarray  # (H, W, 3) uint8, policy size
    depth: np.ndarray  # (H, W) float32 metres, NaN = no return
    delta_pose: np.ndarray  # (6,) translation + rotation vector of this pose in the previous camera frame
    step: int
    time_s: float
    last_action_ok: bool = True
    camera_pose: np.ndarray | None = None  # (4, 4) optical frame in base_link (tf / forward kinematics)
    joints: np.ndarray | None = None  # (6,) arm joint angles (joint_states), ARM_JOINTS order


class Planner(Protocol):
    name: str
    # Optional capability (planners.needs_arm_model reads it, False when absent): True for a
    # planner that plans on the arm's kinematics and the camera model and must be given them by
    # begin(kinematics, camera, crop, seed) outside the simulator (the RVP-style baseline).
    needs_arm_model: bool
    # Optional too: seek(episode) for a planner whose episodes draw from a counter (the random
    # walk): evaluate.EvalJob calls it with the episode's index, so that a worker that runs only
    # some of a run's episodes plays each as one process running them all in turn would.

    def reset(self, sim: Simulator, reset: ResetResult) -> None:
        """Start an episode. Privileged planners (the expert) may keep ``sim``; learned ones must not."""

    def act(self, obs: Observation) -> np.ndarray:
        """(6,) camera twist in the optical frame, m/s and rad/s."""

    def done(self) -> bool:
        """The planner's own stop rule: it considers the view reached."""


@dataclass(frozen=True)
class EpisodeRules:
    """When an episode ends and what counts, for every path: the in-process EpisodeRunner,
    planner_node (its step budget and the planner's stop) and demo_node (judging the episode
    through ROS) all ask these, so the two paths cannot drift apart.

    * The budget: ``max_steps`` commands.
    * The planner's stop: it says it is done *and* sends no motion (a planner that sets done
      while still moving is moving).
    * Without ``run_on`` the episode ends at the first ideal view (after the planner has held
      still ``hold_steps`` steps there): collection, the RVP-style baseline, ``end_on_ideal``;
      with it, it runs on to the planner's stop or the budget, so that both figures are judged.
    * *Reached* is the first ideal view within the budget; *stopped at ideal* the planner's own
      stop judged on the view after it (the closing observation).
    """

    max_steps: int = 50
    run_on: bool = False
    hold_steps: int = 0

    def budget_used(self, commands: int) -> bool:
        return commands >= self.max_steps

    @staticmethod
    def planner_stops(done: bool, twist) -> bool:
        return bool(done) and not np.any(np.asarray(twist))

    def ends_at_ideal(self, reached: bool, held: int = 0) -> bool:
        return bool(reached) and not self.run_on and held >= self.hold_steps

    def kept_rows(self, rows: int, success_step: int) -> int:
        """Observed rows that belong to the episode, before its closing one: without ``run_on``
        those up to the first ideal view (``success_step``, -1 if none)."""
        return success_step if (success_step >= 0 and not self.run_on) else rows

    @staticmethod
    def stopped_at_ideal(stopped: bool, closing_view_ideal: bool) -> bool:
        return bool(stopped) and bool(closing_view_ideal)


@dataclass
class RunnerConfig:
    control_rate_hz: float = 10.0
    max_steps: int = 50
    hold_steps: int = 0  # > 0: after the first ideal view, go on until the planner has held still this many steps
    stop_on_success: bool = True
    record_images: bool = True
    # (width, height) of the observed RGB-D: an ACT policy's own input size (it is rendered at
    # that size, not resized up from a smaller one); None: the camera config's policy size
    image_size: tuple[int, int] | None = None

    def __post_init__(self):
        if self.image_size is not None:
            w, h = self.image_size
            if not (isinstance(w, int) and isinstance(h, int) and 16 <= w <= 4096 and 16 <= h <= 4096):
                raise ConfigError(f"image_size must be two integers (width, height) in 16..4096, got {self.image_size!r}")
        if not 0.5 <= self.control_rate_hz <= 100:
            raise ConfigError(f"control_rate_hz must be in [0.5, 100], got {self.control_rate_hz}")
        if not 1 <= self.max_steps <= 10000:
            raise ConfigError(f"max_steps must be in 1..10000, got {self.max_steps}")
        if self.hold_steps < 0:
            raise ConfigError(f"hold_steps must be >= 0, got {self.hold_steps}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def rules(self) -> EpisodeRules:
        return EpisodeRules(self.max_steps, run_on=not self.stop_on_success, hold_steps=self.hold_steps)


@dataclass
class Episode:
    """Everything recorded about one episode, one row per observed step."""

    metadata: dict
    rgb: np.ndarray  # (T, H, W, 3) uint8 (empty when images were not recorded)
    depth: np.ndarray  # (T, H, W) float32
    delta_pose: np.ndarray  # (T, 6)
    camera_pose: np.ndarray  # (T, 4, 4) camera optical frame in base_link
    joints: np.ndarray  # (T, 6)
    command: np.ndarray  # (T, 6) twist commanded at that step (after clamping); zeros when none
    action_ok: np.ndarray  # (T,) bool: the command was executed
    visible_fraction: np.ndarray  # (T,)
    ideal_view: np.ndarray  # (T,) bool
    time_s: np.ndarray  # (T,) simulated seconds since the episode began

    @property
    def length(self) -> int:
        return len(self.time_s)

    def rows(self, sl: slice, **metadata) -> "Episode":
        """The observed rows ``sl`` of every per-step array (images too, when recorded), with
        ``metadata`` updated by the keyword arguments; times as recorded."""
        from dataclasses import fields, replace

        def cut(a):
            return a[sl] if len(a) else a
        per_step = {f.name: cut(getattr(self, f.name)) for f in fields(self) if f.name != "metadata"}
        return replace(self, metadata={**self.metadata, **metadata}, **per_step)

    @property
    def success(self) -> bool:
        return bool(self.metadata.get("success", False))


@dataclass
class _Log:
    rgb: list = field(default_factory=list)
    depth: list = field(default_factory=list)
    delta_pose: list = field(default_factory=list)
    camera_pose: list = field(default_factory=list)
    joints: list = field(default_factory=list)
    command: list = field(default_factory=list)
    action_ok: list = field(default_factory=list)
    visible_fraction: list = field(default_factory=list)
    ideal_view: list = field(default_factory=list)
    time_s: list = field(default_factory=list)


def moving_metadata(config: SceneConfig) -> dict:
    """How an episode's plants moved, for its metadata (HDF5 attributes): ``disturbance`` (none for
    a scene that stays put: a file without it predates the attribute and may hold moving plants),
    the leaves' amplitude where they sway, and where the target drifts how far and when the drift
    began (a range's draw: each file says what it saw)."""
    if config.disturbance == "none":
        return {"disturbance": "none"}
    kind = config.disturbance
    return {"disturbance": kind,
            **({"sway_amplitude_m": float(config.sway_amplitude_m)} if "sway" in kind else {}),
            **({"target_offset_m": float(config.target_offset_m), "offset_start_s": float(config.offset_start_s)}
               if "offset" in kind else {})}


def sim_config_for(image_size: tuple[int, int] | None):
    """The default SimConfig, its policy-size render at ``(width, height)`` (None: unchanged)."""
    from dataclasses import replace
    base = SimConfig()
    if image_size is None:
        return base
    w, h = image_size
    return replace(base, camera=replace(base.camera, policy_width=int(w), policy_height=int(h)))


def observation_size(planner) -> tuple[int, int] | None:
    """The ``RunnerConfig.image_size`` for ``planner``: its own input size (``planner.image_size``,
    an ACT policy's) where that is larger than the camera config's policy size, so that it sees
    what it was trained on (demonstrations recorded at its size: ``hvp collect --image-size``);
    else None (the config's size, which a smaller policy resizes down as its training did)."""
    return observation_size_of(getattr(planner, "image_size", None))


def observation_size_of(size) -> tuple[int, int] | None:
    """:func:`observation_size` for a policy input size (width, height), or None for none."""
    if size is None:
        return None
    cam = SimConfig().camera
    w, h = (int(v) for v in size)
    return (w, h) if w * h > cam.policy_width * cam.policy_height else None


class EpisodeRunner:
    def __init__(self, sim: Simulator, executor: MotionExecutor, config: RunnerConfig | None = None):
        self.sim = sim
        self.executor = executor
        self.config = config or RunnerConfig()

    @classmethod
    def in_new_simulator(cls, config: RunnerConfig | None = None) -> EpisodeRunner:
        """A runner on a simulator of its own (``runner.sim``; close it when done), its commands
        through a MotionExecutor on the simulator's kinematics: what each collection or
        evaluation worker builds once. ``config.image_size`` sets the size its observations are
        rendered at."""
        sim = Simulator(sim_config_for(config.image_size if config else None))
        return cls(sim, MotionExecutor(sim.kinematics), config)

    def run(self, planner: Planner, seed: int, scene_config: SceneConfig | None = None, viewpoint: int = 0,
            density: int | None = None, demonstrator: str | None = None, extra_metadata: dict | None = None,
            wrap_viewpoint: bool = False) -> Episode:
        cfg = self.config
        rules = cfg.rules
        sim = self.sim
        reset = sim.reset(seed, scene_config, viewpoint, density, wrap_viewpoint=wrap_viewpoint)
        viewpoint = reset.viewpoint.index if reset.viewpoint is not None else -1
        planner.reset(sim, reset)
        dt = cfg.period_s
        steps_per_period = max(1, int(round(dt / sim.config.physics_dt_s)))
        log = _Log()
        prev_pose = sim.kinematics.fk(sim.joints)
        t = 0.0
        compute_overflow = 0.0
        success_step = None
        ik_failures = 0
        failure_reasons: list[str] = []
        planner_stopped = False
        stop_step = None
        last_ok = True
        wall_steps = []
        step = 0
        held = 0  # consecutive zero commands since the first ideal view
        while True:
            joints = sim.joints
            pose = sim.kinematics.fk(joints)
            vis = sim.visibility()
            frame = sim.render(policy_size=True)
            obs = Observation(frame.rgb, frame.depth, delta_pose(prev_pose, pose), step, t, last_ok,
                              camera_pose=pose, joints=joints)
            if vis.ideal_view and success_step is None:
                success_step = step
            finished = (rules.budget_used(step) or planner_stopped
                        or rules.ends_at_ideal(success_step is not None, held))
            if finished:
                self._log(log, obs, pose, joints, np.zeros(6), True, vis, t, cfg.record_images)
                break
            w0, c0 = time.perf_counter(), time.thread_time()
            twist = np.asarray(planner.act(obs), dtype=float)
            wall_steps.append(time.perf_counter() - w0)
            # The planner's own CPU time, not the wall clock: a loaded machine must not change results.
            compute = time.thread_time() - c0
            if rules.planner_stops(planner.done(), twist) and (success_step is None or rules.run_on):
                planner_stopped = True  # gave up or thinks it is there: observed once more, then the end
                stop_step = step
            held = held + 1 if (success_step is not None and not np.any(twist)) else 0
            plan = self.executor.plan(ViewCommand(twist, dt, step=step, source=planner.name), joints, camera_pose=pose)
            last_ok = plan.success
            if plan.success and plan.reason != "hold":
                sim.command(ARM_JOINTS, [(plan.trajectory_duration_s, list(plan.joints))])
            elif not plan.success:
                ik_failures += 1
                if plan.reason not in failure_reasons and len(failure_reasons) < 5:
                    failure_reasons.append(plan.reason)
            self._log(log, obs, pose, joints, plan.twist if plan.success else np.zeros(6), plan.success, vis, t,
                      cfg.record_images)
            prev_pose = pose
            for _ in range(steps_per_period):
                sim.step()
            t += dt
            if compute > dt:  # a slow planner's thinking time counts (as RVP's does)
                compute_overflow += compute - dt
            step += 1
        times = np.array(log.time_s)
        scene = reset.scene
        meta = {
            "seed": scene.seed, "split": split_of(scene.seed), "crop": scene.crop.name,
            "occlusion": scene.config.occlusion, "viewpoint": viewpoint, "density": density or sim.config.viewpoints.density,
            "planner": planner.name, "demonstrator": demonstrator or planner.name,
            "success": success_step is not None,
            "success_step": -1 if success_step is None else int(success_step),
            "time_to_ideal_s": float(success_step * dt + compute_overflow) if success_step is not None else float("nan"),
            "stopped": bool(planner_stopped),
            "stop_step": -1 if stop_step is None else int(stop_step),
            # the view observed after the planner's stop (the arm held still for one period)
            "stopped_at_ideal": rules.stopped_at_ideal(planner_stopped, log.ideal_view[-1]),
            "time_to_stop_s": float(stop_step * dt + compute_overflow) if stop_step is not None else float("nan"),
            "steps": int(step), "ik_failures": int(ik_failures), "ik_failure_reasons": failure_reasons, "planner_stopped": planner_stopped,
            "control_rate_hz": cfg.control_rate_hz, "max_steps": cfg.max_steps,
            "initial_visible_fraction": float(log.visible_fraction[0]),
            "final_visible_fraction": float(log.visible_fraction[-1]),
            "wall_time_per_step_s": float(np.mean(wall_steps)) if wall_steps else 0.0,
            # the planner's CPU time beyond each period, added to time_to_ideal_s and time_to_stop_s
            # (a measurement: it can differ between two runs of the same episode)
            "compute_overflow_s": float(compute_overflow),
            "image_width": int(sim.config.camera.policy_width), "image_height": int(sim.config.camera.policy_height),
            "scene_attempt": int(scene.attempt),
            **moving_metadata(scene.config),
        }
        meta.update(extra_metadata or {})
        h, w = sim.config.camera.policy_height, sim.config.camera.policy_width
        return Episode(
            metadata=meta,
            rgb=np.array(log.rgb, dtype=np.uint8) if log.rgb else np.zeros((0, h, w, 3), np.uint8),
            depth=np.array(log.depth, dtype=np.float32) if log.depth else np.zeros((0, h, w), np.float32),
            delta_pose=np.array(log.delta_pose), camera_pose=np.array(log.camera_pose), joints=np.array(log.joints),
            command=np.array(log.command), action_ok=np.array(log.action_ok, dtype=bool),
            visible_fraction=np.array(log.visible_fraction), ideal_view=np.array(log.ideal_view, dtype=bool),
            time_s=times)

    @staticmethod
    def _log(log: _Log, obs: Observation, pose, joints, command, ok, vis, t, images: bool) -> None:
        if images:
            log.rgb.append(obs.rgb)
            log.depth.append(obs.depth)
        log.delta_pose.append(obs.delta_pose)
        log.camera_pose.append(pose)
        log.joints.append(np.asarray(joints, float))
        log.command.append(np.asarray(command, float))
        log.action_ok.append(bool(ok))
        log.visible_fraction.append(vis.visible_fraction)
        log.ideal_view.append(vis.ideal_view)
        log.time_s.append(t)
