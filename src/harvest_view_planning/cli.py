"""``hvp``: the project's command line. Each subcommand prints human-readable progress on
stderr and, with ``--json``, exactly one JSON object on stdout."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .world.crops import CROP_NAMES
from .errors import HvpError
from .common.parallel import add_worker_arguments
from .common.jsonio import info, print_json


# --------------------------------------------------------------------------- hvp scene
def cmd_scene(args) -> int:
    from .world.config import SceneConfig
    from .experiments.demo import scene_images
    from .world.sim import Simulator
    sim = Simulator()
    try:
        res = sim.reset(args.seed, SceneConfig(crop=args.crop, occlusion=args.occlusion, clutter=args.clutter),
                        None if args.viewpoint < 0 else args.viewpoint, args.density)
        out = Path(args.out)
        shot = scene_images(sim, out)
    finally:
        sim.close()
    vis = shot["visibility"]
    result = {**vis.to_dict(), "scene": res.summary(), "camera_position": sim.camera_pose_world()[:3, 3],
              "joints": res.joints, "files": shot["files"]}
    if args.json:
        print_json(result)
    else:
        info(f"scene {args.seed} ({args.crop}, {args.occlusion}), viewpoint {args.viewpoint} of {res.n_viewpoints}: "
             f"visible_fraction {vis.visible_fraction:.3f}, in_frame {vis.in_frame}, ideal_view {vis.ideal_view}, "
             f"distance {vis.distance_m:.3f} m")
        info(f"wrote {', '.join(shot['files'].values())}")
    return 0


# --------------------------------------------------------------------------- hvp fk
def cmd_fk(args) -> int:
    from .common.geometry import transform_to_pose
    from .arm.robot import BASE_FRAME, CAMERA_FRAME, TOOL_FRAME, default_robot
    q = np.array(args.joints, dtype=float)
    if not np.all(np.isfinite(q)):
        raise HvpError(f"joint values must be finite, got {args.joints}")
    robot = default_robot()
    robot.check_within_limits(q)
    out = {}
    for key, frame in (("tool0", TOOL_FRAME), ("camera", CAMERA_FRAME)):
        p, quat = transform_to_pose(robot.fk(q, frame, base=BASE_FRAME))
        out[key] = {"frame": frame, "position": [round(float(v), 6) for v in p],
                    "orientation_xyzw": [round(float(v), 6) for v in quat]}
    out["base_frame"] = BASE_FRAME
    if args.json:
        print_json(out)
    else:
        for key in ("tool0", "camera"):
            print(f"{out[key]['frame']:<28s} in {BASE_FRAME}: position {out[key]['position']} m, "
                  f"orientation (x y z w) {out[key]['orientation_xyzw']}")
    return 0


# --------------------------------------------------------------------------- hvp ik
def cmd_ik(args) -> int:
    from .common.geometry import pose_to_transform
    from .arm.kinematics import Kinematics
    from .arm.robot import BASE_FRAME, CAMERA_FRAME
    from .world.sim import SimConfig
    values = np.array(args.pose, dtype=float)
    if not np.all(np.isfinite(values)):
        raise HvpError(f"pose values must be finite, got {args.pose}")
    if np.linalg.norm(values[3:]) < 1e-9:
        raise HvpError("the quaternion (QX QY QZ QW) must not be zero")
    seed = np.array(args.seed_joints if args.seed_joints else SimConfig().home_joints, dtype=float)
    res = Kinematics().ik(pose_to_transform(values[:3], values[3:] / np.linalg.norm(values[3:])), seed)
    out = {"success": res.success, "joints": [float(v) for v in res.joints],
           "position_error_m": res.position_error_m, "orientation_error_rad": res.orientation_error_rad,
           "solve_time_s": res.solve_time_s, "reason": res.reason, "frame": CAMERA_FRAME, "base_frame": BASE_FRAME}
    if args.json:
        print_json(out)
    elif res.success:
        print(f"joints (rad): {' '.join(f'{v:.6f}' for v in res.joints)}")
        print(f"residual: {res.position_error_m * 1000:.4f} mm, {np.degrees(res.orientation_error_rad):.5f} deg; "
              f"solved in {res.solve_time_s * 1000:.2f} ms")
    else:
        print(f"no solution: {res.reason} (closest residual {res.position_error_m:.3f} m)")
    return 0 if res.success else 1


# --------------------------------------------------------------------------- hvp demo
def demo_report(result: dict) -> list[str]:
    """``hvp demo``'s closing lines: one per episode, then the summary; both success figures
    (reached, and stopped itself in an ideal view) when the episodes ran on to the planner's stop."""
    s = result["summary"]
    lines = []
    judged_stop = bool(s.get("run_on", True))  # the episodes ran on to the planner's own stop (as hvp report reads it)
    for r in result["rows"]:
        verdict = f"ideal view after {r['time_s']:.1f} s" if r["success"] else "no ideal view"
        if r.get("fault"):
            verdict = f"FAULT, not judged: {r['fault']}"
        elif judged_stop:
            verdict += (f"; stopped itself at {r['time_to_stop_s']:.1f} s, "
                        f"{'in an ideal view' if r['stopped_at_ideal'] else 'not in an ideal view'}"
                        if r["stopped"] else "; did not stop itself")
        lines.append(f"  scene {r['seed']} ({r['crop']}, {r['occlusion']}) viewpoint {r['viewpoint']}: {verdict}, "
                     f"{r['steps']} steps, visible {r['initial_visible_fraction']:.2f} -> "
                     f"{r['final_visible_fraction']:.2f}")
    lo, hi = s["success_rate_ci95"]
    mean_t = f"{s['mean_time_s']:.2f} s" if s.get("mean_time_s") is not None else "-"
    stops = ""
    if judged_stop:
        t_stop = s.get("mean_time_to_stop_s")
        stops = (f"; {s['stopped_at_ideal']}/{s['episodes']} stopped themselves in an ideal view"
                 + (f" (mean {t_stop:.2f} s)" if t_stop is not None else ""))
    faults = f"; {s['faults']} more cut short by a fault of the graph (not judged)" if s.get("faults") else ""
    lines.append(f"{s['planner']} through ROS: {s['successes']}/{s['episodes']} episodes reached the ideal view "
                 f"(95 % CI {lo:.0%}-{hi:.0%}), mean time {mean_t} sim, {s['mean_steps']:.1f} steps{stops}, "
                 f"path {s['mean_path_length_m']:.3f} m, IK failures {s['ik_failures']}{faults}; "
                 f"{result['wall_time_s']} s wall")
    return lines


def cmd_demo(args) -> int:
    """The demo through the ROS graph (launch/demo.launch); ``--in-process`` for the old
    headless one (every crop's initial scene, then ACT in-process)."""
    if args.in_process:
        return cmd_demo_in_process(args)
    from .ros.demo_ros import run_demo_launch
    launch_args = {"episodes": args.episodes, "seed": args.seed, "first_episode": args.first_episode,
                   "crop": args.crop, "occlusion": args.occlusion, "planner": args.planner,
                   "rviz": str(args.rviz).lower(), "record": str(args.record).lower()}
    if args.checkpoint:
        launch_args["checkpoint"] = str(Path(args.checkpoint).expanduser().resolve())
    if args.width:
        launch_args["width"], launch_args["height"] = args.width, args.height or args.width * 3 // 4
    info(f"hvp demo: roslaunch harvest_view_planning demo.launch -> {Path(args.out).resolve()}")
    result = run_demo_launch(args.out, launch_args, private_master=args.private_master, echo=not args.quiet)
    s = result["summary"]
    if args.json:
        print_json(result)
        return 0
    info("")
    for line in demo_report(result):
        info(line)
    info(f"wrote {result['out']}: episode_NN_scene_S.png (before/after), trajectories.png, episodes.csv, "
         f"summary.json, roslaunch.log" + (", bags/" if args.record else ""))
    return 0


def cmd_demo_in_process(args) -> int:
    """Headless and in-process: every crop's initial scene, then the shipped ACT policy on a few
    pepper test scenes (before/after pictures)."""
    from .experiments.demo import run_in_process
    summary = run_in_process(args.out, args.seed, args.occlusion, args.episodes)
    if args.json:
        print_json(summary)
    else:
        for r in summary["scenes"]:
            info(f"{r['crop']:<11s} visible_fraction {r['visible_fraction']:.3f}  ideal {r['ideal_view']}  -> {r['files']['panel']}")
        info(f"contact sheet of every crop's initial view: {summary['contact_sheet']}")
        for r in summary["act_episodes"]:
            info(f"ACT on scene {r['seed']}: {'ideal view after %.1f s' % r['time_s'] if r['success'] else 'no ideal view'}"
                 f" ({r['steps']} steps) -> {r['picture']}")
    return 0


# --------------------------------------------------------------------------- hvp collect / dataset
def image_size_arg(text: str) -> tuple[int, int]:
    """argparse type of ``--image-size``: "WxH" -> (W, H)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 192x144, got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"width and height must be in 16..4096, got {text!r}")
    return w, h


def offset_start_arg(text: str):
    """--offset-start-s: S (seconds) or LO:HI (each scene draws its start in [LO, HI] from its seed)."""
    from .world.disturbance import as_offset_start
    try:
        return as_offset_start(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def disturbance_sizes(args) -> dict:
    """--disturbance-m and --offset-start-s as given (hvp collect and hvp evaluate), refused where
    they would say nothing: without --disturbance, or a drift's start where no target drifts."""
    sizes = {k: v for k, v in (("disturbance_m", args.disturbance_m), ("offset_start_s", args.offset_start_s))
             if v is not None}
    if sizes and args.disturbance == "none":
        raise HvpError("--disturbance-m and --offset-start-s say how plants move: give --disturbance too")
    if args.offset_start_s is not None and "offset" not in args.disturbance:
        raise HvpError(f"--offset-start-s is when the target drifts: --disturbance {args.disturbance} moves no target")
    return sizes


def cmd_collect(args) -> int:
    from .experiments.collect import CollectSpec, collect
    from .common.parallel import check_workers, uses_ray
    spec = CollectSpec(episodes=args.episodes, seed=args.seed, crop=args.crop, occlusion=args.occlusion,
                       density=args.density, out=Path(args.out), bags=args.bags, noise=args.noise,
                       goal_depth=args.goal_depth, takeover_max_step=args.takeover_max_step,
                       disturbance=args.disturbance, image_size=args.image_size, track_target=args.track_target,
                       expert=args.expert, **disturbance_sizes(args))
    if args.recovery and args.dagger:
        raise HvpError("choose one of --recovery and --dagger")
    if args.image_size and (args.recovery or args.dagger):
        raise HvpError("--dagger and --recovery record at their checkpoint's input size: no --image-size")
    check_workers(args.workers, args.ray_address)
    workers = {"workers": args.workers, "address": args.ray_address}
    if args.ros and uses_ray(args.workers, args.ray_address):
        raise HvpError("--ros drives one live graph: no --workers or --ray-address")
    if args.dagger or args.recovery:
        name = "--dagger" if args.dagger else "--recovery"
        if args.expert != "path":
            raise HvpError(f"{name} labels with the path expert's own rules: no --expert {args.expert}")
        if args.ros or args.bags:
            raise HvpError(f"{name} runs its episodes here or on --workers and writes HDF5 only (no --ros, no --bags)")
        if args.dagger:
            from .experiments.dagger import collect_dagger
            summary = collect_dagger(spec, args.dagger, **workers)
            line = (f"{summary['written']} DAgger episodes ({summary['states']} states labelled by the expert, "
                    f"{summary['expert_searches']} searches; the policy reached the ideal view in "
                    f"{summary['policy_reached']} of {summary['episodes']})")
        else:
            from .experiments.recovery import collect_recovery
            summary = collect_recovery(spec, args.recovery, **workers)
            line = (f"{summary['written']} recovery demonstrations of {summary['episodes']} episodes "
                    f"({summary['policy_solved_before_takeover']} solved by the policy before the takeover)")
        if args.json:
            print_json(summary)
        else:
            say_retried(summary)
            info(f"{line}; wrote {summary['out']} in {summary['wall_time_s']} s")
        return 0
    if args.ros:
        # (--disturbance-m and --offset-start-s without --disturbance were refused by disturbance_sizes)
        if (args.disturbance != "none" or args.noise or args.goal_depth or args.image_size or args.track_target
                or args.expert != "path"):
            raise HvpError("--disturbance (and its sizes), --noise, --goal-depth, --track-target, --expert and "
                           "--image-size are in-process only (hvp collect without --ros)")
        from .ros.collect_ros import collect_ros
        summary = collect_ros(spec)
    else:
        write_bag = None
        if spec.bags:
            from .ros.bags import write_episode_bag as write_bag  # the ROS edge, handed to the core
        summary = collect(spec, write_bag=write_bag, **workers)
    if args.json:
        print_json(summary)
    else:
        say_retried(summary)
        info(f"{summary['episodes']} episodes, expert success {summary['success_rate']:.1%}, "
             f"mean {summary['mean_steps']:.1f} steps, {summary['mean_time_to_ideal_s']:.2f} s to the ideal view; "
             f"wrote {summary['out']} in {summary['wall_time_s']} s")
    return 0


def cmd_dataset_info(args) -> int:
    from .episodes.dataset import dataset_info
    ds = dataset_info(args.dir)
    if args.json:
        print_json(ds)
    else:
        info(f"{ds['folder']}: {ds['episodes']} episodes ({ds['successful']} successful, "
             f"{ds['success_rate']:.1%}), {ds['steps']} steps "
             f"({ds['steps_per_episode']['min']}-{ds['steps_per_episode']['max']} per episode), "
             f"images {', '.join(ds['image_sizes'])}, crops {', '.join(ds['crops'])}")
        info(f"action mean {ds['action_mean']}\naction std  {ds['action_std']}\naction |max| {ds['action_abs_max']}")
    for why in ds["skipped"]:
        info(f"skipped: {why}")
    return 0


def cmd_dataset_annotate(args) -> int:
    """Say how the plants of an older data set moved (episodes/targets.annotate_folder): exit
    status 2 when a file already says otherwise (named; it is left as it is)."""
    from .episodes.targets import annotate_folder
    from .world.disturbance import DISTURBANCE_M, OFFSET_START_S
    sizes = disturbance_sizes(args)  # refuses sizes that would say nothing
    summary = annotate_folder(args.dir, args.disturbance, sizes.get("disturbance_m", DISTURBANCE_M),
                              sizes.get("offset_start_s", OFFSET_START_S))
    if args.json:
        print_json(summary)
    else:
        info(f"{summary['folder']}: annotated {summary['annotated']} episodes as --disturbance {args.disturbance}, "
             f"{summary['unchanged']} already said so, {len(summary['refused'])} refused")
        for why in summary["refused"]:
            info(f"refused: {why}")
    return 2 if summary["refused"] else 0


def cmd_dataset_convert(args) -> int:
    """Bags -> HDF5 episodes (ros/bags.convert_bags): a bad bag is reported by name and the
    others still converted; exit status 2 when none could be."""
    from .ros.bags import convert_bags
    from .world.sim import SimConfig
    cam = SimConfig().camera
    summary = convert_bags(args.bags, args.out, cam.policy_width, cam.policy_height)
    if args.json:
        print_json(summary)
    else:
        info(f"converted {summary['converted']} of {summary['converted'] + summary['failed']} bags into {summary['out']}")
    return 0 if summary["converted"] else 2


def cmd_dataset_export(args) -> int:
    """Episodes -> the original ACT code's layout (export.export_act)."""
    from .experiments.export import export_act
    summary = export_act(args.data, args.out, camera=args.camera, action=args.action)
    if args.json:
        print_json({k: v for k, v in summary.items() if k != "files"})
    else:
        info(f"exported {summary['episodes']} episodes of {summary['episode_len']} steps (shorter ones held still "
             f"to that length) into {summary['out']}: camera_names ['{args.camera}'], state_dim 6, action "
             f"{summary['action']} ({summary['action_dim']}); {summary['out']}/export.json maps them to their sources")
    return 0


def say_retried(summary: dict) -> None:
    """Name the episodes that lost their Ray worker and were played again on another."""
    for r in summary.get("retried_episodes", []):
        info(f"episode {r['episode']} (scene {r['seed']}) was retried on another worker: {r['reason']}")


# --------------------------------------------------------------------------- hvp train / evaluate
def cmd_train(args) -> int:
    from .act.train import run_train_command
    return run_train_command(args)


def cmd_probe(args) -> int:
    from .act.probe import describe
    from .act.train import probe_checkpoint
    if args.fit_episodes < 1:
        raise HvpError(f"--fit-episodes must be at least 1, got {args.fit_episodes}")
    out = probe_checkpoint(args.checkpoint, args.data, args.fit_episodes)
    if args.json:
        print_json(out)
    else:
        info(f"{out['checkpoint']}: {out['val_episodes']} held-out episodes, Δp fit on {out['fit_episodes']} "
             "training episodes")
        print(describe(out["demo_fit"]))
    return 0


def ros_image_size(args) -> tuple[int, int]:
    """``hvp evaluate --ros``'s published image size: --width/--height, else the in-process
    runner's for this planner (an ACT policy larger than 128x96 at its own size, as
    episodes.observation_size renders it; else 128x96), so both paths see the same pixels."""
    if args.width or args.height:
        width = args.width or args.height * 4 // 3
        return width, args.height or width * 3 // 4
    if args.planner == "act":
        from .act.policy import load_checkpoint
        from .episodes.episode import observation_size_of
        c = load_checkpoint(args.checkpoint).config  # its input size only: no planner, no network run
        size = observation_size_of((c.image_width, c.image_height))
        if size is not None:
            return size
    return 128, 96


def cmd_evaluate(args) -> int:
    from .experiments.evaluate import EvalSpec, evaluate, markdown_table, training_seeds
    from .common.parallel import check_workers, uses_ray
    check_workers(args.workers, args.ray_address)
    training, args.checkpoint = training_seeds(args.planner, args.checkpoint)
    if args.ros and uses_ray(args.workers, args.ray_address):
        raise HvpError("--ros drives one live graph: no --workers or --ray-address")
    stop_overrides = {k: v for k, v in (("done_threshold", args.done_threshold), ("done_patience", args.done_patience),
                                        ("done_max_twist", args.done_max_twist), ("done_run_on", args.done_run_on),
                                        ("refusal_backoff", args.refusal_backoff),
                                        ("refusal_hold_steps", args.refusal_hold),
                                        ("creep_floor_mps", args.creep_floor)) if v is not None}
    sizes = disturbance_sizes(args)
    if args.expert_track_target and args.planner != "expert":
        raise HvpError(f"--expert-track-target is how the scripted expert moves: --planner {args.planner} is not it")
    if args.ros:
        if args.ablate or args.disturbance != "none" or stop_overrides:
            raise HvpError("--ablate, --disturbance and the stop-rule overrides are in-process only "
                           "(hvp evaluate without --ros)")
        if args.temporal_ensemble is not None:
            raise HvpError("--temporal-ensemble is in-process only: planner_node runs the checkpoint's own setting")
    ensemble = {"on": True, "off": False}.get(args.temporal_ensemble)
    spec = EvalSpec(planner=args.planner, checkpoint=args.checkpoint, scenes=args.scenes, seed=args.seed,
                    crop=args.crop, occlusion=args.occlusion, density=args.density, max_steps=args.max_steps,
                    out=Path(args.out) if args.out else None, training_seeds=training, temporal_ensemble=ensemble,
                    split=args.split, ablation=args.ablate, disturbance=args.disturbance, stop_overrides=stop_overrides,
                    expert_track_target=args.expert_track_target, **sizes)
    if args.ros:
        from .ros.demo_ros import evaluate_ros
        summary, out = evaluate_ros(spec, *ros_image_size(args))
        if args.json:
            print_json(summary)
        else:
            lo, hi = summary["success_rate_ci95"]
            info(f"{args.planner} (ROS graph): success {summary['successes']}/{summary['episodes']} = "
                 f"{summary['success_rate']:.1%} (95 % CI {lo:.1%}-{hi:.1%}); wrote {out}")
            print(markdown_table(summary), end="")
        return 0
    summary = evaluate(spec, workers=args.workers, address=args.ray_address)
    if args.json:
        print_json(summary)
    else:
        say_retried(summary)
        lo, hi = summary["success_rate_ci95"]
        info(f"{args.planner}: success {summary['successes']}/{summary['episodes']} = {summary['success_rate']:.1%} "
             f"(95 % CI {lo:.1%}-{hi:.1%}), mean time {summary['mean_time_s']:.2f} s (median "
             f"{summary['median_time_s']:.2f} s), {summary['mean_steps']:.1f} steps, path "
             f"{summary['mean_path_length_m']:.3f} m, joint travel {summary['mean_joint_travel_rad']:.2f} rad, "
             f"IK failures {summary['ik_failures']}")
        if spec.run_on:
            slo, shi = summary["stopped_at_ideal_ci95"]
            info(f"  stopped at ideal {summary['stopped_at_ideal']}/{summary['episodes']} = "
                 f"{summary['stopped_at_ideal_rate']:.1%} (95 % CI {slo:.1%}-{shi:.1%}), mean time to the stop "
                 f"{summary['mean_time_to_stop_s']:.2f} s; {summary['stopped']} stopped on their own")
        for crop, v in summary["per_crop"].items():
            info(f"  {crop:<11s} {v['success_rate']:.1%} of {v['episodes']}")
        print(markdown_table(summary), end="")
    return 0


def cmd_tune_stop(args) -> int:
    from .common.parallel import check_workers
    from .experiments import stoptune
    out = Path(args.out)
    check_workers(args.workers, args.ray_address)
    results, rollouts = stoptune.tune(out, args.checkpoint, args.scenes, args.seed, args.crop, args.max_steps,
                                      rollouts_from=args.rollouts, disturbance=args.disturbance,
                                      workers=args.workers, address=args.ray_address)
    best = results[0]
    if args.json:
        print_json(best.as_dict())
        return 0
    n = best.episodes
    print(stoptune.markdown(results), end="")
    info(f"no stop at all: {sum(bool(r.ideal.any()) for r in rollouts)}/{n} reach an ideal view within "
         f"{args.max_steps} steps")
    twist = f" while |twist| < {best.done_max_twist:g}" if best.done_max_twist > 0 else ""
    twist += f", then drive on {best.done_run_on} step(s)" if best.done_run_on else ""
    info(f"best rule: stop when P(ideal view) > {best.done_threshold:g} for {best.done_patience} step(s){twist}: "
         f"{best.stopped_at_ideal}/{n} stop at an ideal view, {best.reached}/{n} "
         f"reach one (replayed; wrote {out}/sweep.md, sweep.png)")
    ckpt = args.checkpoint or "CHECKPOINT"
    where = (f"--scenes {n}" if not args.rollouts or len(args.rollouts) == 1
             else "--scenes N --crop C (each pooled scene set)")
    info(f"confirm with real episodes: hvp evaluate --split val --checkpoint {ckpt} {where} --done-threshold "
         f"{best.done_threshold:g} --done-patience {best.done_patience} --done-max-twist {best.done_max_twist:g} "
         f"--done-run-on {best.done_run_on}")
    return 0


# --------------------------------------------------------------------------- hvp bench
def cmd_report(args) -> int:
    from .experiments.report import build_report
    cmd = "hvp report " + " ".join([f"--run {d}" for d in args.run] + [f"--curve {d}" for d in args.curve]
                                   + [f"--crops {d}" for d in args.crops] + [f"--ablation {d}" for d in args.ablation])
    written = build_report(args.run, args.out, args.images, curve=args.curve or None, crops=args.crops or None,
                           command=cmd, ablations=args.ablation or None)
    if args.json:
        print_json(written)
    else:
        info(f"wrote {written['markdown']} and {', '.join(written['images'])}")
    return 0


def cmd_study(args) -> int:
    from .common.parallel import check_workers
    from .experiments import study
    check_workers(args.workers, args.ray_address)
    pool = {"workers": args.workers, "address": args.ray_address}
    if args.study == "curve":
        try:
            demos = [int(v) for v in args.demos.split(",") if v.strip()]
        except ValueError:
            raise HvpError(f"--demos must be comma-separated integers, got {args.demos!r}") from None
        result = study.run_curve(args.out, args.crop, demos, args.steps, args.scenes or 100, args.seed, **pool)
    else:
        crops = CROP_NAMES if args.crops == "all" else [c.strip() for c in args.crops.split(",") if c.strip()]
        result = study.run_crops(args.out, crops, args.demos, args.steps, args.scenes or 50, args.seed, **pool)
    if args.json:
        print_json(result)
    else:
        info(f"wrote {result['out']}")
    return 0


def cmd_bench(args) -> int:
    from .experiments import bench
    if args.scaling:
        results = bench.run_scaling(scenes=args.scenes, train_steps=args.train_steps)
        write = bench.write_scaling_md
    else:
        results = bench.run_benchmarks(quick=args.quick)
        write = bench.write_benchmarks_md
    if args.write:
        write(Path(args.write), results)
        info(f"updated {args.write}")
    if args.json:
        print_json(results)
    else:
        for k, v in results.items():
            info(f"{k:<34s} {v}")
    return 0


JSON_HELP = "print the result as one JSON object on stdout (progress and messages stay on stderr)"


def package_version() -> str:
    """The version in package.xml (the catkin package's, which setup.py shares)."""
    import re
    from importlib import metadata
    xml = Path(__file__).resolve().parents[2] / "package.xml"
    if xml.is_file():
        found = re.search(r"<version>([^<]+)</version>", xml.read_text())
        if found:
            return found.group(1).strip()
    try:
        return metadata.version("harvest_view_planning")
    except metadata.PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    from .world.config import OCCLUSION_LEVELS
    from .world.crops import CROP_NAMES
    p = argparse.ArgumentParser(prog="hvp", description="harvest_view_planning command line. Exit status: 0 done, "
                                "1 a run-time error (the message says why), 2 a usage error, 130 interrupted (Ctrl-C)")
    p.add_argument("--version", action="version", version=f"hvp (harvest_view_planning) {package_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scene", help="build a seeded scene and write its initial RGB, depth and segmentation PNGs")
    s.add_argument("--seed", type=int, required=True, help="scene seed (train < 1000000 <= test)")
    s.add_argument("--crop", choices=CROP_NAMES, default="pepper")
    s.add_argument("--occlusion", choices=OCCLUSION_LEVELS, default="medium")
    s.add_argument("--viewpoint", type=int, default=0, help="occluded initial viewpoint index; -1 = home pose")
    s.add_argument("--density", type=int, default=None, help="viewpoints on the cap (default from config)")
    s.add_argument("--clutter", action="store_true", help="add background clutter")
    s.add_argument("--out", default="out/scene", help="folder for the PNGs")
    s.add_argument("--json", action="store_true", help=JSON_HELP)
    s.set_defaults(func=cmd_scene)

    f = sub.add_parser("fk", help="forward kinematics: tool0 and camera poses in base_link")
    f.add_argument("joints", nargs=6, type=float, metavar="J", help="six joint positions, rad")
    f.add_argument("--json", action="store_true", help=JSON_HELP)
    f.set_defaults(func=cmd_fk)

    k = sub.add_parser("ik", help="inverse kinematics: joints for a camera pose in base_link")
    k.add_argument("pose", nargs=7, type=float, metavar="V", help="X Y Z QX QY QZ QW of camera_color_optical_frame")
    k.add_argument("--seed-joints", nargs=6, type=float, metavar="J", help="start the search here (default: home)")
    k.add_argument("--json", action="store_true", help=JSON_HELP)
    k.set_defaults(func=cmd_ik)

    d = sub.add_parser("demo", help="the view-planning demo through ROS (launch/demo.launch): pictures, "
                                     "trajectory plot, episodes.csv, summary.json")
    d.add_argument("--out", default="out/demo", help="folder for what the demo writes")
    d.add_argument("--episodes", type=int, default=3, help="test episodes (in-process: ACT episodes, 0 = none)")
    d.add_argument("--seed", type=int, default=0, help="first test scene offset: scene 1000000 + seed + i")
    d.add_argument("--first-episode", type=int, default=0, help="start at this episode of hvp evaluate's plan")
    d.add_argument("--crop", default="pepper", help="a crop, or 'all' (in turn)")
    d.add_argument("--occlusion", choices=OCCLUSION_LEVELS + ("mixed",), default="mixed",
                   help="light, medium, heavy or mixed (in turn, as hvp evaluate)")
    d.add_argument("--planner", choices=("act", "random"), default="act")
    d.add_argument("--checkpoint", default=None, help="ACT checkpoint (default: the shipped one)")
    d.add_argument("--width", type=int, default=0, help="camera image width (default 640; height 3/4 of it)")
    d.add_argument("--height", type=int, default=0, help="camera image height")
    d.add_argument("--rviz", action="store_true", help="open RViz (rviz/view_planning.rviz) while it runs")
    d.add_argument("--record", action="store_true", help="write a rosbag of the whole run into OUT/bags")
    d.add_argument("--private-master", action="store_true",
                   help="run on a private ROS master on a free port (default: ROS_MASTER_URI's, or one roslaunch starts)")
    d.add_argument("--quiet", action="store_true", help="do not echo roslaunch's output (it is kept in OUT/roslaunch.log)")
    d.add_argument("--in-process", action="store_true",
                   help="no ROS: every crop's initial view (crops.png) and ACT episodes in-process")
    d.add_argument("--json", action="store_true", help=JSON_HELP)
    d.set_defaults(func=cmd_demo)

    c = sub.add_parser("collect", help="scripted-expert demonstrations on the train split")
    c.add_argument("--episodes", type=int, required=True)
    c.add_argument("--seed", type=int, default=0, help="first train scene (episode i uses scene seed + i)")
    c.add_argument("--crop", default="pepper", help="a crop, or 'all' for the nine in turn")
    c.add_argument("--occlusion", default="mixed", help="light, medium, heavy, or 'mixed' (in turn)")
    c.add_argument("--density", type=int, default=None, help="initial viewpoints on the cap (default 50)")
    c.add_argument("--out", required=True, help="dataset folder (episode_NNNN.hdf5)")
    c.add_argument("--bags", action="store_true", help="also write one rosbag per episode into OUT/bags")
    c.add_argument("--ros", action="store_true", help="run through the live ROS graph (sim_node, ik_node, recorder)")
    c.add_argument("--recovery", metavar="CHECKPOINT", default=None,
                   help="DAgger-style recovery demonstrations: this ACT checkpoint drives until the expert takes over "
                        "(at a seeded step 3..--takeover-max-step or the first refused action); only the expert's part "
                        "is written, labelled with the expert's commands")
    c.add_argument("--dagger", metavar="CHECKPOINT", default=None,
                   help="true DAgger: this ACT checkpoint drives every episode and the expert labels every state it "
                        "visits (with --noise, the policy's commands are perturbed; labels never are)")
    c.add_argument("--noise", type=float, default=0.0,
                   help="DART: seeded, correlated noise on the expert's commands (1 = 0.025 m/s, 0.125 rad/s std, "
                        "each episode draws its scale in [0, NOISE]); labels are the expert's clean commands")
    c.add_argument("--takeover-max-step", type=int, default=25,
                   help="--recovery: the expert takes over at a seeded step in 3..N (or at the first refusal)")
    c.add_argument("--goal-depth", type=float, default=0.0,
                   help="end the expert's paths this fraction further inside the ideal region (0..1)")
    c.add_argument("--track-target", action="store_true",
                   help="the expert's path follows the target as it moves (plants that move): demonstrations that "
                        "answer a drift when it happens, not only at the path's end")
    c.add_argument("--expert", choices=("path", "feedback"), default="path",
                   help="path: the scripted expert follows the path it planned from the first pose (under --noise "
                        "it pulls the camera back to where the path is at that time); feedback: each command is "
                        "a function of the current pose, the last step's motion and the goal (labels a single "
                        "frame can explain)")
    c.add_argument("--disturbance-m", type=float, default=None, metavar="M",
                   help="with --disturbance: how far the plants move (default 0.03; as hvp evaluate)")
    c.add_argument("--offset-start-s", type=offset_start_arg, default=None, metavar="S|LO:HI",
                   help="with --disturbance offset or sway+offset: when the target starts to drift (default 0.1 s); "
                        "LO:HI: each scene draws its start in that range from its seed (drifts at any time)")
    c.add_argument("--image-size", type=image_size_arg, default=None, metavar="WxH",
                   help="record the images at this size (e.g. 192x144) for a policy of that input size "
                        "(act.image_width x act.image_height; default: config/sim.yaml's camera policy_width x "
                        "policy_height, 128x96). --dagger and --recovery record at their policy's size")
    from .world.disturbance import DISTURBANCES
    c.add_argument("--disturbance", choices=DISTURBANCES, default="none",
                   help="demonstrate on plants that move (sway, offset, sway+offset; see hvp evaluate)")
    add_worker_arguments(c)
    c.add_argument("--json", action="store_true", help=JSON_HELP)
    c.set_defaults(func=cmd_collect)

    ds = sub.add_parser("dataset", help="inspect or convert demonstration data")
    dsub = ds.add_subparsers(dest="dataset_command", required=True)
    di = dsub.add_parser("info", help="episodes, steps, success rate and action statistics")
    di.add_argument("dir")
    di.add_argument("--json", action="store_true", help=JSON_HELP)
    di.set_defaults(func=cmd_dataset_info)
    da = dsub.add_parser("annotate", help="say how the plants of a data set recorded before episodes carried it moved "
                                          "(the target head's labels need it: act.target_weight)")
    da.add_argument("dir")
    da.add_argument("--disturbance", choices=DISTURBANCES, required=True,
                    help="what moved in the collection (its hvp collect --disturbance; none: nothing)")
    da.add_argument("--disturbance-m", type=float, default=None, metavar="M",
                    help="its --disturbance-m (default 0.03)")
    da.add_argument("--offset-start-s", type=offset_start_arg, default=None, metavar="S|LO:HI",
                    help="its --offset-start-s (default 0.1 s; LO:HI is drawn per scene as collect drew it)")
    da.add_argument("--json", action="store_true", help=JSON_HELP)
    da.set_defaults(func=cmd_dataset_annotate)
    dc = dsub.add_parser("convert", help="recorded bags -> HDF5 training episodes (smoothed actions)")
    dc.add_argument("bags", help="folder of episode bags (a killed recorder's NAME.bag.active is converted from a "
                                 "reindexed copy, marked interrupted; the file itself is never modified)")
    dc.add_argument("--out", required=True)
    dc.add_argument("--json", action="store_true", help=JSON_HELP)
    dc.set_defaults(func=cmd_dataset_convert)
    dx = dsub.add_parser("export", help="write episodes in the layout the original ACT code loads (episode_{i}.hdf5, "
                                        "observations/images/<camera>, qpos, qvel, action)")
    dx.add_argument("--format", choices=("act",), default="act", help="the target layout (act: tonyzhaozh/act)")
    dx.add_argument("--data", action="append", required=True,
                    help="dataset folder of episode_*.hdf5 files; repeat for several (trainable episodes only)")
    dx.add_argument("--out", required=True, help="an empty folder for episode_0.hdf5 ... and export.json")
    dx.add_argument("--camera", default="wrist", help="camera name, as in the ACT task config's camera_names")
    dx.add_argument("--action", choices=("twist", "qpos"), default="twist",
                    help="twist: the camera twist labels this package trains on; qpos: the next joint angles")
    dx.add_argument("--json", action="store_true", help=JSON_HELP)
    dx.set_defaults(func=cmd_dataset_export)

    t = sub.add_parser("train", help="train the ACT policy on a demonstration folder")
    t.add_argument("--data", required=True, action="append",
                   help="dataset folder of episode_*.hdf5 files (hvp collect); repeat to train on several")
    t.add_argument("--out", required=True, help="run folder for policy.pt, loss.png and metrics.json")
    t.add_argument("--config", default=None, help="ACT config YAML (default: config/act.yaml's values)")
    t.add_argument("--steps", type=int, default=None, help="training steps (overrides the config)")
    t.add_argument("--seed", type=int, default=None, help="seed of the split, sampling and initialisation")
    t.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: cuda when available)")
    t.add_argument("--max-episodes", type=int, default=None,
                   help="train on the first N episodes of the folder only (default: all)")
    t.add_argument("--init", default=None, metavar="CHECKPOINT",
                   help="start from this checkpoint's weights and statistics (a DAgger round's fine-tuning)")
    t.add_argument("--strict", action="store_true",
                   help="refuse to train if any episode file is bad (default: name each bad file on stderr, skip "
                        "it, train on the rest and list it in metrics.json's skipped_files)")
    t.add_argument("--json", action="store_true", help="print the metrics as one JSON object on stdout")
    t.set_defaults(func=cmd_train)  # torch is imported only when training runs

    pr = sub.add_parser("probe", help="what the live image is worth to a checkpoint on its held-out demonstrations "
                                      "(offline, seconds): L1 with the live frame, the first frame, Δp zero, "
                                      "against a linear fit on Δp alone")
    pr.add_argument("checkpoint", help="an ACT checkpoint hvp train wrote (it names its held-out episodes)")
    pr.add_argument("--data", action="append", default=None,
                    help="a folder of its episodes (repeat; default: the folders it was trained on)")
    pr.add_argument("--fit-episodes", type=int, default=300,
                    help="training episodes the Δp-only fit is made on (seeded choice; default 300)")
    pr.add_argument("--json", action="store_true", help="print the figures as one JSON object on stdout")
    pr.set_defaults(func=cmd_probe)

    e = sub.add_parser("evaluate", help="success rate and timing on unseen test scenes")
    e.add_argument("--planner", choices=("act", "rvp", "random", "expert"), default="act",
                   help="act (learned), rvp (the RVP-style voxel-map baseline), random (lower bound) or expert "
                        "(privileged upper bound)")
    e.add_argument("--checkpoint", default=None, help="ACT checkpoint (default: the shipped one)")
    e.add_argument("--scenes", type=int, default=100)
    e.add_argument("--seed", type=int, default=0, help="first test scene offset (scene 1000000 + seed + i)")
    e.add_argument("--crop", default="pepper", help="a crop, or 'all'")
    e.add_argument("--occlusion", default="mixed", help="light, medium, heavy or mixed")
    e.add_argument("--density", type=int, default=None, help="test viewpoint density (default 72)")
    e.add_argument("--max-steps", type=int, default=50,
                   help="step budget: control steps at 10 Hz; for rvp, planning iterations (views), each with "
                        "its open-loop move (episodes capped at 120 s)")
    e.add_argument("--out", default=None, help="folder for episodes.csv and summary.json")
    e.add_argument("--temporal-ensemble", choices=("on", "off"), default=None,
                   help="act: ensemble overlapping action chunks (on, the paper's) or run the newest chunk's "
                        "first action (off); default: the checkpoint's setting (off for the shipped one)")
    e.add_argument("--split", choices=("test", "val"), default="test",
                   help="test: scenes from 1000000 (the reported figures); val: the reserved validation scenes "
                        "from 900000 (all tuning, ablations, checkpoint selection)")
    from .episodes.ablation import ABLATIONS
    e.add_argument("--ablate", choices=ABLATIONS, default=None,
                   help="doctor what the planner sees: frozen-image (the first frame throughout), blank-image "
                        "(grey, 0.3 m depth), zero-dp (pose change forced to zero) or first-action (the planner's "
                        "first twist sent at every step: what no feedback at all reaches)")
    e.add_argument("--done-threshold", type=float, default=None,
                   help="act with a done head: stop when P(ideal view) exceeds this (default: the checkpoint's)")
    e.add_argument("--done-patience", type=int, default=None,
                   help="act with a done head: ... for this many steps in a row (default: the checkpoint's)")
    e.add_argument("--done-max-twist", type=float, default=None,
                   help="act with a done head: ... while its own twist norm stays below this (0 = no such condition)")
    e.add_argument("--done-run-on", type=int, default=None, metavar="STEPS",
                   help="act: once the stop rule has fired, drive on for this many steps before stopping "
                        "(default: the checkpoint's; 0 = stop at once)")
    e.add_argument("--refusal-backoff", type=float, default=None,
                   help="act: scale of a twist after each refused one in a row (default: the checkpoint's)")
    e.add_argument("--refusal-hold", type=int, default=None, metavar="STEPS",
                   help="act: after a refusal, keep the backed-off scale for this many executed actions before "
                        "raising it one step (default: the checkpoint's; 0 = back to full at once)")
    e.add_argument("--creep-floor", type=float, default=None, metavar="M_PER_S",
                   help="act: a twist slower than this while the view does not look ideal is scaled up to it "
                        "(default: the checkpoint's; 0 = off)")
    from .world.disturbance import DISTURBANCES
    e.add_argument("--disturbance", choices=DISTURBANCES, default="none",
                   help="plants that move: sway (leaves oscillate, 3 cm), offset (the target drifts 3 cm from where "
                        "the first frame shows it) or both; seeded per scene")
    e.add_argument("--disturbance-m", type=float, default=None, metavar="M",
                   help="with --disturbance: how far the plants move, the target's drift and the leaves' amplitude "
                        "(default 0.03; at most 0.2)")
    e.add_argument("--offset-start-s", type=offset_start_arg, default=None, metavar="S|LO:HI",
                   help="with --disturbance offset or sway+offset: when the target starts to drift, in simulated "
                        "seconds after the episode began (default 0.1: right after the first frame; later, when the "
                        "arm is on its way, only a policy that watches sees it); LO:HI: each scene draws its start "
                        "in that range from its seed")
    e.add_argument("--expert-track-target", action="store_true",
                   help="--planner expert: its path follows the target as it moves (hvp collect --track-target)")
    e.add_argument("--ros", action="store_true",
                   help="through the live ROS graph (demo.launch on a private master; act, rvp or random)")
    e.add_argument("--width", type=int, default=None,
                   help="--ros: published image width (default: the in-process size, 128 or an ACT policy's larger "
                        "input width, so that both paths see the same pixels; 640 for RealSense-sized frames the "
                        "planners resize)")
    e.add_argument("--height", type=int, default=None,
                   help="--ros: published image height (default: the in-process size; with --width, 3/4 of it)")
    add_worker_arguments(e)
    e.add_argument("--json", action="store_true", help=JSON_HELP)
    e.set_defaults(func=cmd_evaluate)

    ts = sub.add_parser("tune-stop", help="choose an ACT checkpoint's stop rule on validation scenes (one set of "
                                          "no-stop rollouts, every rule replayed on them)")
    ts.add_argument("--checkpoint", default=None, help="ACT checkpoint with a done head (default: the shipped one)")
    ts.add_argument("--scenes", type=int, default=100, help="validation scenes (900000 + seed + i)")
    ts.add_argument("--seed", type=int, default=0)
    ts.add_argument("--crop", default="pepper", help="a crop, or 'all'")
    ts.add_argument("--max-steps", type=int, default=50)
    ts.add_argument("--disturbance", choices=DISTURBANCES, default="none",
                    help="plants that move in the recorded scenes (sway, offset or sway+offset): a rule for "
                         "moving plants too, pooled with static sets by --from")
    ts.add_argument("--out", default="runs/tune_stop", help="folder: rollouts.npz, sweep.json, sweep.md, sweep.png")
    ts.add_argument("--from", dest="rollouts", action="append", default=None, metavar="NPZ",
                    help="replay the rules on rollouts recorded before (OUT/rollouts.npz) instead of running; "
                         "repeat it to pool scene sets (e.g. pepper and the nine crops: one rule for both)")
    add_worker_arguments(ts)
    ts.add_argument("--json", action="store_true", help=JSON_HELP)
    ts.set_defaults(func=cmd_tune_stop)

    b = sub.add_parser("bench", help="timing benchmarks (docs/BENCHMARKS.md)")
    b.add_argument("--write", default=None, help="update this markdown file's generated section")
    b.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    b.add_argument("--scaling", action="store_true",
                   help="instead: evaluation on 2 Ray workers vs 1 process, Ray's start-up, training on 2 torchrun "
                        "ranks vs 1 (minutes; its own section of the markdown file)")
    b.add_argument("--scenes", type=int, default=20, help="--scaling: evaluation scenes (default 20)")
    b.add_argument("--train-steps", type=int, default=40, help="--scaling: training steps (default 40)")
    b.add_argument("--json", action="store_true", help=JSON_HELP)
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("report", help="the paper's Table I, per-crop and demos-curve tables and plots, from "
                                      "evaluation folders")
    r.add_argument("--run", action="append", default=[], metavar="DIR",
                   help="an hvp evaluate --out folder (repeat: act, rvp, expert, random ...)")
    r.add_argument("--curve", action="append", default=[], metavar="DIR",
                   help="an eval_N folder of hvp study curve (repeat for each N)")
    r.add_argument("--crops", action="append", default=[], metavar="DIR",
                   help="a CROP/eval folder of hvp study crops (repeat for each crop)")
    r.add_argument("--ablation", action="append", default=[], metavar="DIR",
                   help="an hvp evaluate --out folder, live or --ablate (repeat): the ablation table and each "
                        "policy's closed-loop gain")
    r.add_argument("--out", default="docs/RESULTS.md", help="markdown file to write")
    r.add_argument("--images", default="docs/images", help="folder for the PNGs")
    r.add_argument("--json", action="store_true", help=JSON_HELP)
    r.set_defaults(func=cmd_report)

    st = sub.add_parser("study", help="multi-stage experiments: collect, train, evaluate (resumable)")
    stsub = st.add_subparsers(dest="study", required=True, metavar="KIND")
    sc = stsub.add_parser("curve", help="success vs number of demonstrations for one crop")
    sc.add_argument("--crop", choices=CROP_NAMES, default="pepper")
    sc.add_argument("--demos", default="10,25,50,100", help="comma-separated demonstration counts")
    sc.add_argument("--out", default="runs/study_curve_pepper")
    sk = stsub.add_parser("crops", help="for each crop: its own demonstrations, a policy, its unseen scenes")
    sk.add_argument("--crops", default="all", help="comma-separated crops, or all")
    sk.add_argument("--demos", type=int, default=50)
    sk.add_argument("--out", default="runs/study_crops")
    for q in (sc, sk):
        q.add_argument("--steps", type=int, default=6000,
                       help="training steps (default 6000, as every published checkpoint here)")
        q.add_argument("--scenes", type=int, default=None, help="test scenes per evaluation (default 100 curve, 50 crops)")
        q.add_argument("--seed", type=int, default=0, help="first train scene and first test scene offset")
        add_worker_arguments(q)
        q.add_argument("--json", action="store_true", help=JSON_HELP)
    st.set_defaults(func=cmd_study)

    from .detector.commands import add_detect_parser
    add_detect_parser(sub)  # hvp detect data|train|confidence|image; torch is imported only when one runs
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)  # usage errors exit with 2 (argparse)
    try:
        return args.func(args)
    except HvpError as err:
        print(f"hvp {args.command}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\nhvp {args.command}: interrupted; files finished before the interrupt are complete", file=sys.stderr)
        return 130
