"""The demo's bookkeeping: which episodes to run, what one episode looked like from outside the
planner, and the files a run leaves behind (no rospy here).

The ROS supervisor (``ros/demo_node.py``, started by ``launch/demo.launch``) feeds an
:class:`EpisodeTrace` one row per control step (the camera pose from tf, the joint states, the
IK verdict, the simulator's ground truth) and turns it into the same
:class:`~harvest_view_planning.episodes.episode.Episode` shape the in-process runner returns, so that
:func:`~harvest_view_planning.experiments.evaluate.episode_row` and
:func:`~harvest_view_planning.experiments.evaluate.summarise` give rows and summaries with exactly the
fields of ``hvp evaluate``. A run folder holds ``episodes.csv``, ``summary.json``,
``episode_NN_scene_S.png`` (before/after) and ``trajectories.png``; the first two are written
and read back by :func:`evaluate.write_results` / :func:`evaluate.read_results`, as for
``hvp evaluate``.

Episode plan: episode ``i`` is episode ``first_episode + i`` of
``ScenePlan(episodes, seed, crop, occlusion, split="test")``, at the test viewpoint density
with the viewpoint index wrapped modulo the scene's count, as :func:`evaluate.evaluate` does.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..world.config import SceneConfig
from ..world.sceneplan import ScenePlan
from ..episodes.episode import Episode, EpisodeRules
from ..errors import ConfigError
from ..common.geometry import invert_transform


@dataclass
class DemoSpec:
    episodes: int = 3
    seed: int = 0  # first scene offset: scene 1000000 (test; val: 900000) + seed + i, as hvp evaluate --seed
    first_episode: int = 0  # start at this episode of the plan (episode i of hvp evaluate = first_episode i)
    crop: str = "pepper"
    occlusion: str = "mixed"
    density: int = 0  # 0 = the test density of the sim config (72)
    max_steps: int = 50
    planner: str = "act"
    split: str = "test"  # test: the reported scenes; val: the tuning split (hvp evaluate --ros --split val)

    def __post_init__(self):
        if self.split not in ("test", "val"):
            raise ConfigError(f"split must be test or val (train scenes are seen in training), got {self.split!r}")
        if self.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.first_episode < 0:
            raise ConfigError(f"first_episode must be >= 0, got {self.first_episode}")
        if not 1 <= self.max_steps <= 10000:
            raise ConfigError(f"max_steps must be in 1..10000, got {self.max_steps}")
        if self.density < 0:
            raise ConfigError(f"density must be >= 0 (0 = the test density), got {self.density}")
        self._plan = ScenePlan(self.first_episode + self.episodes, self.seed, self.crop, self.occlusion,
                               split=self.split)  # validates crop and occlusion

    def episode_plan(self, i: int) -> tuple[int, SceneConfig, int]:
        """(scene seed, scene config, viewpoint index before wrapping) of the demo's episode ``i``."""
        return self._plan.episode(self.first_episode + i)


@dataclass
class EpisodeTrace:
    """One episode as seen from outside the planner, one row per observed step.

    Row 0 is the view before the first command; row k the view after k commands; the last row
    closes the episode (no command), as in the in-process runner's Episode.
    """

    seed: int
    crop: str
    occlusion: str
    viewpoint: int
    planner: str
    density: int
    max_steps: int
    initial_visible_fraction: float = float("nan")
    time_s: list = field(default_factory=list)  # simulated seconds since the first command (row 0: 0)
    camera_pose: list = field(default_factory=list)  # (4, 4) optical frame in base_link
    joints: list = field(default_factory=list)  # (6,)
    action_ok: list = field(default_factory=list)  # the command issued at this row was executed
    visible_fraction: list = field(default_factory=list)
    ideal_view: list = field(default_factory=list)
    ik_failures: int = 0
    ik_failure_reasons: list = field(default_factory=list)
    compute_s: list = field(default_factory=list)  # the planner's wall time per step
    time_to_ideal_s: float = float("nan")  # simulated seconds from the first command to the first ideal view
    success_step: int = -1  # commands issued before the first ideal view
    stop_reason: str = ""
    target_position: np.ndarray | None = None  # (3,) in base_link, for the plot
    run_on: bool = False  # the episode went on after the first ideal view (until the planner's stop)
    stopped: bool = False  # the planner declared itself done
    stop_step: int = -1  # commands issued before its stop
    time_to_stop_s: float = float("nan")  # simulated seconds from the first command to its stop
    fault: str = ""  # why the graph cut the episode short (ik_node stopped answering): not the planner's failure

    def add(self, time_s: float, camera_pose: np.ndarray, joints: np.ndarray, visible_fraction: float,
            ideal_view: bool, action_ok: bool = True) -> None:
        self.time_s.append(float(time_s))
        self.camera_pose.append(np.asarray(camera_pose, float).reshape(4, 4))
        self.joints.append(np.asarray(joints, float).reshape(6))
        self.action_ok.append(bool(action_ok))
        self.visible_fraction.append(float(visible_fraction))
        self.ideal_view.append(bool(ideal_view))

    def mark_ideal(self, time_s: float, step: int) -> None:
        """The simulator's ground truth saw the first ideal view ``time_s`` after the first command,
        after ``step`` commands."""
        if self.success_step < 0:
            self.time_to_ideal_s, self.success_step = float(time_s), int(step)

    def add_ik_failure(self, reason: str) -> None:
        self.ik_failures += 1
        if reason not in self.ik_failure_reasons and len(self.ik_failure_reasons) < 5:
            self.ik_failure_reasons.append(reason)

    @property
    def success(self) -> bool:
        return self.success_step >= 0

    @property
    def steps(self) -> int:
        """Commands issued: up to the first ideal view when the episode ended there (as the runner
        counts), all of them when it ran on."""
        return self.success_step if (self.success and not self.run_on) else max(len(self.time_s) - 1, 0)

    def to_episode(self) -> Episode:
        """The trace as an Episode without images (what evaluate.episode_row reads)."""
        if not self.time_s:
            raise ConfigError(f"episode on scene {self.seed} has no steps recorded")
        n = len(self.time_s)
        meta = {
            "seed": self.seed, "split": "test", "crop": self.crop, "occlusion": self.occlusion,
            "viewpoint": self.viewpoint, "density": self.density, "planner": self.planner,
            "demonstrator": self.planner, "success": self.success, "success_step": self.success_step,
            "time_to_ideal_s": self.time_to_ideal_s if self.success else float("nan"), "steps": self.steps,
            "ik_failures": int(self.ik_failures), "ik_failure_reasons": list(self.ik_failure_reasons),
            "control_rate_hz": 10.0, "max_steps": self.max_steps,
            "initial_visible_fraction": (self.initial_visible_fraction if math.isfinite(self.initial_visible_fraction)
                                         else self.visible_fraction[0]),
            "final_visible_fraction": self.visible_fraction[-1],
            "wall_time_per_step_s": float(np.mean(self.compute_s)) if self.compute_s else 0.0,
            # nothing added: on the ROS path the clock runs on while the planner thinks
            "compute_overflow_s": 0.0,
            "stop_reason": self.stop_reason, "fault": self.fault,
            "stopped": bool(self.stopped), "stop_step": int(self.stop_step),
            # judged on the closing view: the arm has finished its last command after the stop
            "stopped_at_ideal": EpisodeRules.stopped_at_ideal(self.stopped, bool(self.ideal_view) and self.ideal_view[-1]),
            "time_to_stop_s": float(self.time_to_stop_s) if self.stopped else float("nan"),
        }
        return Episode(metadata=meta, rgb=np.zeros((0, 1, 1, 3), np.uint8), depth=np.zeros((0, 1, 1), np.float32),
                       delta_pose=np.zeros((n, 6)), camera_pose=np.array(self.camera_pose), joints=np.array(self.joints),
                       command=np.zeros((n, 6)), action_ok=np.array(self.action_ok, bool),
                       visible_fraction=np.array(self.visible_fraction), ideal_view=np.array(self.ideal_view, bool),
                       time_s=np.array(self.time_s))


#: what a demo run writes into its folder; a new run removes the last one's first, so that no
#: picture of an earlier run (another seed, more episodes) is left to be read as this one's
DEMO_RESULTS = ("summary.json", "episodes.csv", "trajectories.png", "trajectories.npz", "episode_*_scene_*.png")


def clear_demo_results(out: Path) -> list[Path]:
    """Remove an earlier demo run's results (:data:`DEMO_RESULTS`) from ``out``; return them."""
    gone = sorted({p for pattern in DEMO_RESULTS for p in Path(out).glob(pattern) if p.is_file()})
    for p in gone:
        p.unlink(missing_ok=True)
    return gone


# --------------------------------------------------------------------------- in-process (hvp demo --in-process)
def run_in_process(out: str | Path, seed: int = 0, occlusion: str = "mixed", episodes: int = 3) -> dict:
    """Headless, no ROS: every crop's initial scene (``hvp scene``'s panel per crop and a contact
    sheet, crops.png), then the shipped ACT policy on the first ``episodes`` pepper test scenes
    through :func:`evaluate.evaluate` (a before/after picture each, as the ROS demo draws).
    Writes ``OUT/summary.json`` and returns it."""
    import cv2
    from tqdm import tqdm

    from ..world.crops import CROP_NAMES
    from ..common.images import hstack, label, vstack, write_png
    from ..common.jsonio import plain
    from ..world.sim import Simulator
    from ..world.viewpoints import scene_seed
    out = Path(out)
    occlusion = "medium" if occlusion == "mixed" else occlusion
    sim = Simulator()
    rows, results = [], []
    try:
        for crop in tqdm(CROP_NAMES, desc="scenes", unit="crop", file=sys.stderr):
            res = sim.reset(scene_seed("test", seed), SceneConfig(crop=crop, occlusion=occlusion), 0)
            shot = scene_images(sim, out / crop)
            vis = shot["visibility"]
            results.append({"crop": crop, **vis.to_dict(), "files": shot["files"], "n_viewpoints": res.n_viewpoints})
            rows.append(label(shot["rgb"], f"{crop}: visible {vis.visible_fraction:.2f}", scale=0.8))
    finally:
        sim.close()
    sheet = vstack([hstack(rows[i:i + 3]) for i in range(0, len(rows), 3)])
    sheet = cv2.resize(sheet, (sheet.shape[1] // 2, sheet.shape[0] // 2), interpolation=cv2.INTER_AREA)
    sheet_path = write_png(out / "crops.png", sheet)
    clear_demo_results(out / "act")
    act = _act_episodes(out / "act", episodes) if episodes > 0 else []
    summary = {"out": str(out), "contact_sheet": str(sheet_path), "scenes": results, "act_episodes": act}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=plain))
    return summary


def _act_episodes(out: Path, n: int) -> list[dict]:
    """The shipped ACT policy on the first ``n`` pepper test scenes, run as ``hvp evaluate`` runs
    them (on to the policy's own stop); each row of :func:`evaluate.episode_row` gets the path of
    its before/after picture (``OUT/episode_NN_scene_S.png``), the target ringed."""
    from ..world.camera import intrinsics
    from .evaluate import EvalSpec, episode_row, evaluate
    from ..common.images import write_png
    rows = []

    def picture(ep, sim) -> None:
        row = episode_row(ep)
        t_bw = sim.robot.base_from_world()  # camera poses are in base_link
        target = np.append(sim.world.scene.target_position, 1.0)
        radius = sim.world.scene.crop.radius_m

        def circle(k: int):
            img = ep.rgb[k]
            kk = intrinsics(img.shape[1], img.shape[0], sim.config.camera.vfov_deg).k
            return target_circle(kk, (invert_transform(ep.camera_pose[k]) @ t_bw @ target)[:3], radius)
        pic = before_after_picture(ep.rgb[0], ep.rgb[-1], row, target_before=circle(0), target_after=circle(-1))
        row["picture"] = str(write_png(out / f"episode_{len(rows):02d}_scene_{row['seed']}.png", pic))
        rows.append(row)
    evaluate(EvalSpec(planner="act", scenes=n, crop="pepper", occlusion="mixed", max_steps=50, record_images=True),
             on_episode=picture)
    return rows


# --------------------------------------------------------------------------- pictures
def scene_images(sim, out: Path, prefix: str = "") -> dict:
    """Render the current camera view and write RGB, depth and segmentation PNGs plus a
    labelled panel (``hvp scene``); returns the visibility, the file names and the RGB image."""
    from ..common.images import colourize_depth, colourize_segmentation, hstack, label, write_png
    world = sim.world
    frame = sim.render(segmentation=True)
    vis = sim.visibility()
    kinds = {bid: b.kind for bid, b in zip(world.body_ids, world.scene.bodies)}
    depth_rgb = colourize_depth(frame.depth)
    seg_rgb = colourize_segmentation(frame.segmentation, kinds)
    files = {
        "rgb": write_png(out / f"{prefix}rgb.png", frame.rgb),
        "depth": write_png(out / f"{prefix}depth.png", depth_rgb),
        "segmentation": write_png(out / f"{prefix}segmentation.png", seg_rgb),
    }
    scene = world.scene
    title = (f"{scene.crop.name} seed {scene.seed} {scene.config.occlusion}: visible {vis.visible_fraction:.2f}, "
             f"in frame {vis.in_frame}, ideal {vis.ideal_view}, {vis.distance_m:.2f} m")
    panel = hstack([label(frame.rgb, title), label(depth_rgb, "depth (near red, far blue, black = no return)"),
                    label(seg_rgb, "segmentation: target red, fruit orange, occluders light green")])
    files["panel"] = write_png(out / f"{prefix}panel.png", panel)
    return {"visibility": vis, "files": {k: str(v) for k, v in files.items()}, "rgb": frame.rgb}


def _caption(img: np.ndarray, lines: list[str], colour=(255, 255, 255), scale: float = 0.5) -> np.ndarray:
    """``img`` under a dark band holding ``lines`` of text."""
    import cv2
    line_h = int(22 * scale / 0.5)
    band = np.full((line_h * len(lines) + 6, img.shape[1], 3), 40, np.uint8)
    for k, text in enumerate(lines):
        cv2.putText(band, text, (6, line_h * (k + 1) - 4), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)
    return np.vstack([band, img])


def target_circle(k: np.ndarray, target_in_camera: np.ndarray, radius_m: float) -> tuple[float, float, float] | None:
    """(u, v, radius) in pixels of a sphere of ``radius_m`` at ``target_in_camera`` (optical
    frame, metres) seen through the 3x3 intrinsics ``k``; None when it is behind the camera."""
    x, y, z = (float(v) for v in target_in_camera)
    if z <= 1e-3:
        return None
    return k[0, 0] * x / z + k[0, 2], k[1, 1] * y / z + k[1, 2], k[0, 0] * radius_m / z


def _mark(img: np.ndarray, circle, scale: float) -> np.ndarray:
    """Copy of ``img`` with a yellow ring (and, if outside the image, an arrow at the edge) where
    the target is."""
    import cv2
    out = img.copy()
    if circle is None:
        return out
    h, w = img.shape[:2]
    u, v, r = (c * scale for c in circle)
    r = max(r * 1.15, 8.0)
    if 0 <= u < w and 0 <= v < h:
        cv2.circle(out, (int(round(u)), int(round(v))), int(round(r)), (255, 230, 0), 2, cv2.LINE_AA)
    else:  # point to it from the edge
        cu, cv_ = np.clip(u, 12, w - 13), np.clip(v, 12, h - 13)
        d = np.array([u - w / 2, v - h / 2])
        d = d / (np.linalg.norm(d) + 1e-9)
        start = (int(cu - 30 * d[0]), int(cv_ - 30 * d[1]))
        cv2.arrowedLine(out, start, (int(cu), int(cv_)), (255, 230, 0), 2, cv2.LINE_AA, tipLength=0.4)
    return out


def before_after_picture(before: np.ndarray, after: np.ndarray, row: dict, height: int = 288,
                         target_before=None, target_after=None) -> np.ndarray:
    """Before and after camera images side by side, labelled with the visible fraction and the
    verdict of the simulator's ground truth (green: ideal view reached); the target fruit ringed
    in yellow where ``target_before``/``target_after`` (:func:`target_circle`, in the images'
    own pixels) say it is."""
    import cv2

    from ..common.images import hstack

    def big(img, circle=None):
        scale = height / img.shape[0]
        img = cv2.resize(img, (int(img.shape[1] * scale), height), interpolation=cv2.INTER_AREA)
        return _mark(img, circle, scale)
    ok = bool(row["success"])
    verdict = f"IDEAL VIEW after {row['time_s']:.1f} s" if ok else "no ideal view"
    if "stopped" not in row:
        stop = ""
    elif row.get("stopped"):
        stop = (f"stopped itself at {row['time_to_stop_s']:.1f} s, in an ideal view" if row.get("stopped_at_ideal")
                else "stopped itself, in a view that is not ideal")
    else:
        stop = "did not stop itself within the budget"
    left = _caption(big(before, target_before), [f"{row['crop']} scene {row['seed']} ({row['occlusion']}), viewpoint "
                                  f"{row['viewpoint']}", f"before: target (yellow) {row['initial_visible_fraction']:.0%} visible"]
                    + ([""] if stop else []))
    right = _caption(big(after, target_after), [f"{verdict} ({row['planner']}, {row['steps']} steps)"]
                     + ([stop] if stop else [])
                     + [f"after: target (yellow) {row['final_visible_fraction']:.0%} visible"],
                     colour=(120, 255, 120) if ok else (255, 150, 150))
    return hstack([left, right])


def trajectory_plot(traces: list[EpisodeTrace], path: str | Path) -> Path:
    """The camera's path per episode in base_link (3-D), start, end and target marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    n = len(traces)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig = Figure(figsize=(4.6 * cols, 4.4 * rows), dpi=100)
    FigureCanvasAgg(fig)
    for k, tr in enumerate(traces):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        p = np.array([t[:3, 3] for t in tr.camera_pose]) if tr.camera_pose else np.zeros((0, 3))
        if len(p):
            ax.plot(p[:, 0], p[:, 1], p[:, 2], "-", color="tab:blue", lw=1.5, label="camera path")
            ax.scatter(*p[0], color="tab:orange", s=30, label="start")
            ax.scatter(*p[-1], color="tab:green" if tr.success else "tab:gray", marker="s", s=30,
                       label="ideal view" if tr.success else "end (not ideal)")
            # The optical axis (z) at the start and the end, 5 cm long.
            for t in (tr.camera_pose[0], tr.camera_pose[-1]):
                a = t[:3, 3] + 0.05 * t[:3, 2]
                ax.plot([t[0, 3], a[0]], [t[1, 3], a[1]], [t[2, 3], a[2]], color="k", lw=0.8)
        if tr.target_position is not None:
            ax.scatter(*tr.target_position, color="tab:red", marker="*", s=120, label="target fruit")
            pts = np.vstack([p, tr.target_position[None]]) if len(p) else tr.target_position[None]
        else:
            pts = p
        if len(pts):  # equal scale on the three axes, so the path is not distorted
            c = (pts.min(axis=0) + pts.max(axis=0)) / 2
            r = max(float(np.ptp(pts, axis=0).max()) / 2, 0.05) * 1.1
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
        verdict = f"ideal after {tr.time_to_ideal_s:.1f} s" if tr.success else "no ideal view"
        ax.set_title(f"scene {tr.seed} vp {tr.viewpoint}: {verdict}\n{tr.steps} steps", fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_zlabel("z (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("camera path in base_link (black: optical axis at start and end)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
