"""The named mutations ``make mutation`` applies (test/mutation/run.py): each breaks one safety,
honesty or metric guard the way a careless edit could, and names the unit tests that must then
fail. An edit is (file, exact text found once, replacement); a mutation whose text is no longer
in the file is reported stale, so a refactor cannot retire a mutation silently."""
from __future__ import annotations

from dataclasses import dataclass

MOTION = "src/harvest_view_planning/arm/motion.py"
T_MOTION = "test/unit/test_motion.py"
T_WORLD = "test/unit/test_world.py"


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    edits: tuple[tuple[str, str, str], ...]  # (path from the repository root, old text, new text)
    tests: tuple[str, ...]  # pytest node ids that must fail


MUTATIONS = [
    # ----------------------------------------------------------------- files from anywhere
    Mutation("weights_only_false", "checkpoints and detector models unpickled with code allowed",
             (("src/harvest_view_planning/common/torchfiles.py", 'torch.load(path, map_location="cpu", weights_only=True)',
               'torch.load(path, map_location="cpu", weights_only=False)'),),
             ("test/unit/test_act.py::test_a_malicious_checkpoint_is_refused_without_advice_to_load_it_anyway",
              "test/unit/test_detector.py::test_a_malicious_model_file_is_refused_without_advice_to_load_it_anyway")),
    # ----------------------------------------------------------------- the speed limits
    Mutation("speed_limit_012", "the code's default linear limit no longer the one config/ik.yaml and ik.launch set",
             ((MOTION, "max_linear_speed_mps: float = 0.10", "max_linear_speed_mps: float = 0.12"),),
             (f"{T_MOTION}::test_ik_yaml_holds_the_codes_limits",
              "test/unit/test_launch_files.py::test_ik_launch_defaults_are_the_codes_limits")),
    Mutation("lag_shift_off", "an arm running a late trajectory counts as stopped: the queue is dropped, the composed pose lost",
             ((MOTION, "        if lag is not None:\n", "        if False:\n"),),
             (f"{T_MOTION}::test_an_arm_running_a_late_trajectory_shifts_the_plan_and_keeps_the_composed_end",)),
    Mutation("lag_velocity_unchecked", "a stopped or braking arm on the path read as a late one: the queue shifted, "
             "the stopped arm then given less time than planned for the rest",
             ((MOTION, "            if np.any(np.abs(velocities - v) > self.VELOCITY_TOLERANCE * np.abs(v) + self.REST_RAD_S):\n"
                       "                continue\n", "            pass\n"),),
             (f"{T_MOTION}::test_a_braking_arm_is_stopped_not_late",
              f"{T_MOTION}::test_a_path_that_doubles_back_is_matched_on_the_leg_the_arm_is_on")),
    Mutation("reanchor_off", "a trajectory sent after slow planning keeps its motion's old start: the controller "
             "gets motion already under way and the next trajectory asks the arm to catch up",
             ((MOTION, "            if delta > MIN_HOLD_S:\n", "            if False:\n"),),
             (f"{T_MOTION}::test_camera_speed_holds_with_late_trajectories_and_stale_joints[ci-first-plan-70ms]",
              f"{T_MOTION}::test_a_trajectory_sent_after_slow_planning_starts_its_new_motion_a_lead_later")),
    Mutation("sent_not_shifted", "after a lag shift the motion already sent counts as new: a hold is inserted in the "
             "middle of a motion under way",
             ((MOTION, "            self._sent_until_s += lag  # what was sent is the same motion, later\n", ""),),
             (f"{T_MOTION}::test_a_lag_shift_moves_what_was_sent_with_it",)),
    Mutation("settling_off", "a motion from rest starts from joints measured before the last motion ended or while "
             "the arm still moved",
             ((MOTION, "        if joints_stamp_s is None:\n            return None\n        last_end",
               "        if True:\n            return None\n        last_end"),),
             (f"{T_MOTION}::test_camera_speed_holds_with_late_trajectories_and_stale_joints[transit-250ms]",
              f"{T_MOTION}::test_a_motion_from_rest_waits_for_a_measurement_of_the_arm_at_rest")),
    Mutation("catch_up_unbounded", "the trajectory follower (sim_node's controller) catches a late arm up on the "
             "sender's schedule, faster than planned",
             (("src/harvest_view_planning/arm/trajectory.py",
               "        scheduled = self._sent_setpoint(self._elapsed) if running else None\n",
               "        scheduled = None\n"),),
             ("test/unit/test_trajectory.py::test_an_arm_behind_its_sender_is_not_caught_up_faster_than_planned",
              f"{T_MOTION}::test_camera_speed_holds_with_late_trajectories_and_stale_joints[ci-first-transit-60ms]")),
    Mutation("hold_rushed", "a late arm is brought to a replacement's hold at the sender's scheduled position in "
             "the hold's own time, faster than it was sent to move",
             (("src/harvest_view_planning/arm/trajectory.py",
               "            need = left / hold_rate if hold_rate > 1e-12 else 0.0", "            need = 0.0"),),
             ("test/unit/test_trajectory.py::test_a_late_arm_is_not_rushed_to_a_hold_where_its_schedule_ended",)),
    Mutation("tune_stop_static_only", "hvp tune-stop --disturbance records its rollouts on static plants all the same",
             (("src/harvest_view_planning/experiments/stoptune.py",
               "run_on=True, disturbance=disturbance, planner_stop=False)", "run_on=True, planner_stop=False)"),),
             ("test/unit/test_stoptune.py::test_rollouts_on_plants_that_move_are_recorded_on_moving_plants",)),
    Mutation("run_on_ignored", "the ACT planner stops as soon as its stop rule fires, ignoring done_run_on",
             (("src/harvest_view_planning/act/policy.py",
               "            self._run_on = int(self.config.done_run_on)\n", "            self._run_on = 0\n"),),
             ("test/unit/test_closed_loop.py::test_after_the_rule_fires_the_policy_drives_on_for_its_run_on_steps",)),
    Mutation("clock_jump_kept", "a clock that went back (a restarted simulator) keeps the old clock's queue end "
             "and dropped-motion horizon",
             ((MOTION, "        if not jumped:\n            return None", "        if True:\n            return None"),),
             (f"{T_MOTION}::test_a_clock_that_goes_back_forgets_the_queue_of_the_old_clock",)),
    Mutation("clamp_off", "the command's speed is never clamped",
             ((MOTION, "scale = _speed_scale(v, w, lim)", "scale = 1.0"),),
             (f"{T_MOTION}::test_overspeed_is_clamped_keeping_the_direction",)),
    Mutation("clamp_angular_off", "only the linear speed is clamped",
             ((MOTION, "lim.max_angular_speed_rad_s / w if w > 0 else 1.0)", "1.0)"),),
             (f"{T_MOTION}::test_overspeed_is_clamped_keeping_the_direction",)),
    Mutation("clamp_before_frame", "the clamp applied to the twist as sent, before tool0/camera_link -> optical",
             ((MOTION, "            twist = self._frame_adjoint[cmd.frame_id] @ twist\n", ""),
              (MOTION, "        return twist * scale, scale < 1.0",
               "        return self._frame_adjoint[cmd.frame_id] @ (twist * scale), scale < 1.0")),
             (f"{T_MOTION}::test_random_twists_in_every_accepted_frame_move_the_camera_within_the_limits",)),
    Mutation("label_clamp_off", "DART and recovery labels (motion.clamp_twist) not clamped",
             ((MOTION, "    return twist * _speed_scale(float(np.linalg.norm(twist[:3])), float(np.linalg.norm(twist[3:])), limits)",
               "    return twist"),),
             (f"{T_MOTION}::test_clamp_twist_is_the_executors_clamp",)),
    Mutation("queue_overlap", "a queued action starts now instead of when the queued motion ends",
             ((MOTION, "start_s = max(now_s + cfg.start_lead_s, self.end_s)", "start_s = now_s + cfg.start_lead_s"),
              (MOTION, "if start_s - self.end_s < MIN_HOLD_S:", "if False:")),
             (f"{T_MOTION}::test_camera_speed_holds_whatever_the_rate",)),
    Mutation("queue_never_full", "a burst of commands queues without bound",
             ((MOTION, "if wait > cfg.max_queue_s:", "if False:"),),
             (f"{T_MOTION}::test_a_burst_fills_the_queue_then_drops",)),
    # ----------------------------------------------------------------- the command rules
    Mutation("nan_twist_unchecked", "a NaN or infinite twist is not refused as such",
             ((MOTION, "if twist.shape != (6,) or not np.all(np.isfinite(twist)):", "if twist.shape != (6,):"),),
             (f"{T_MOTION}::test_bad_commands_are_refused_with_the_reason",
              f"{T_MOTION}::test_refusals_carry_a_code_without_the_values")),
    Mutation("nan_duration_unchecked", "a NaN duration passes the duration rule",
             ((MOTION, "if not np.isfinite(cmd.duration_s) or cmd.duration_s <= 0", "if cmd.duration_s <= 0"),),
             (f"{T_MOTION}::test_bad_commands_are_refused_with_the_reason",)),
    Mutation("stale_unchecked", "old commands are run",
             ((MOTION, "if age > lim.max_age_s:", "if False:"),),
             (f"{T_MOTION}::test_bad_commands_are_refused_with_the_reason",)),
    # ----------------------------------------------------------------- swings
    Mutation("swing_guard_ik", "IK returns a far solution instead of refusing the swing",
             (("src/harvest_view_planning/arm/kinematics.py",
               "if max_joint_step_rad is not None and best_dist > max_joint_step_rad:", "if False:"),),
             ("test/unit/test_kinematics.py::test_a_large_jump_is_rejected_as_a_swing",)),
    Mutation("swing_limit_not_passed", "MotionExecutor.plan asks IK without the swing limit",
             ((MOTION, "res = self.kin.ik(target, joints, max_joint_step_rad=self.limits.max_joint_step_rad)",
               "res = self.kin.ik(target, joints)"),),
             (f"{T_MOTION}::test_a_swing_is_refused_by_plan_and_by_plan_path",)),
    Mutation("swing_guard_path", "plan_path lets small waypoint steps add up to a swing",
             ((MOTION, "if step > lim.max_joint_step_rad:", "if False:"),),
             (f"{T_MOTION}::test_a_swing_is_refused_by_plan_and_by_plan_path",)),
    # ----------------------------------------------------------------- the success metric
    Mutation("visible_threshold_040", "an ideal view needs only 40 % of the fruit visible",
             (("src/harvest_view_planning/world/config.py", "min_visible_fraction: float = 0.95", "min_visible_fraction: float = 0.40"),),
             (f"{T_WORLD}::test_the_ideal_view_boundaries",)),
    Mutation("min_distance_0", "no minimum distance to the fruit",
             (("src/harvest_view_planning/world/config.py", "min_distance_m: float = 0.15", "min_distance_m: float = 0.0"),),
             (f"{T_WORLD}::test_the_ideal_view_boundaries",)),
    Mutation("max_distance_085", "an ideal view as far as 0.85 m",
             (("src/harvest_view_planning/world/config.py", "max_distance_m: float = 0.60", "max_distance_m: float = 0.85"),),
             (f"{T_WORLD}::test_the_ideal_view_boundaries",)),
    Mutation("ideal_ignores_distance", "the distance rule dropped from ideal_view",
             (("src/harvest_view_planning/world/world.py", "and in_frame and vc.min_distance_m <= distance <= vc.max_distance_m",
               "and in_frame"),),
             (f"{T_WORLD}::test_the_ideal_view_boundaries",)),
    Mutation("stopped_at_ideal_ignores_view", "any planner stop counts as stopped at ideal",
             (("src/harvest_view_planning/episodes/episode.py", "return bool(stopped) and bool(closing_view_ideal)",
               "return bool(stopped)"),),
             ("test/unit/test_closed_loop.py::test_a_planner_stop_ends_the_episode_and_is_judged_on_the_view_it_stopped_in",)),
    # ----------------------------------------------------------------- honest evaluation
    Mutation("training_seeds_empty", "a checkpoint's training scenes are not read, so not refused",
             (("src/harvest_view_planning/experiments/evaluate.py", 'return set(int(s) for s in meta.get("train_seeds", [])), ckpt',
               "return set(), ckpt"),),
             ("test/unit/test_evaluate.py::test_evaluating_a_checkpoint_on_its_training_scenes_is_refused",)),
    Mutation("split_always_test", "split_of calls every scene a test scene",
             (("src/harvest_view_planning/world/viewpoints.py", '    if seed < VAL_SEED_OFFSET:\n        return "train"\n'
               '    return "val" if seed < TEST_SEED_OFFSET else "test"', '    return "test"'),),
             ("test/unit/test_closed_loop.py::test_the_validation_split_is_a_reserved_block_disjoint_from_train_and_test",)),
    Mutation("rvp_peeks_at_the_fruit", "the RVP planner reads the simulator's fruit position at reset",
             (("src/harvest_view_planning/planners/rvp.py", "reset.scene.crop,\n                       int(reset.scene.seed))",
               "reset.scene.crop,\n                       int(reset.scene.seed + 0 * reset.scene.target_position[0]))"),),
             ("test/unit/test_rvp.py::test_rvp_through_the_runner_finds_the_ideal_view_with_only_what_a_real_arm_has",)),
    # ----------------------------------------------------------------- recording (rostest tier: ~5 s)
    Mutation("recorder_sigint_not_closed", "recorder_node leaves its episode open when stopped with Ctrl-C",
             (("src/harvest_view_planning/ros/recorder_node.py", "rospy.on_shutdown(self.shutdown)", "pass"),),
             ("test/rostest/test_rostests.py::test_rostest[recorder_sigint]",)),
    # ----------------------------------------------------------------- the policy
    Mutation("lr_schedule_not_applied", "training logs the annealed rate but the optimizer keeps the constant one",
             (("src/harvest_view_planning/act/train.py", '                group["lr"] = base * factor', '                group["lr"] = base'),),
             ("test/unit/test_act.py::test_training_follows_the_schedule",)),
    Mutation("ensemble_oldest_first", "the temporal ensemble weights the oldest prediction most (the original ACT code)",
             (("src/harvest_view_planning/act/ensembler.py", "w = self.weights[:n]  # (n,)", "w = self.weights[:n][::-1]  # (n,)"),),
             ("test/unit/test_act.py::test_ensemble_equals_the_papers_weighted_sum",)),
    Mutation("ensemble_unnormalised", "the temporal ensemble's weights not normalised",
             (("src/harvest_view_planning/act/ensembler.py", "(w[:, None] * preds).sum(axis=0) / w.sum()",
               "(w[:, None] * preds).sum(axis=0)"),),
             ("test/unit/test_act.py::test_ensemble_equals_the_papers_weighted_sum",)),
    # ----------------------------------------------------------------- DAgger labels
    Mutation("dagger_ideal_not_held", "an ideal view off the expert's path gets a fresh search, not \"hold still\"",
             (("src/harvest_view_planning/experiments/dagger.py", "            if self.sim.visibility().ideal_view:\n                return np.zeros(6)  # off",
               "            if False:\n                return np.zeros(6)  # off"),),
             ("test/unit/test_dagger.py::test_an_ideal_view_off_the_experts_path_is_labelled_hold_still_without_a_new_search",)),
    Mutation("dagger_no_replan", "the labeller never searches again when the policy drives off the path",
             (("src/harvest_view_planning/experiments/dagger.py", "if dist > self.replan_m or turn > self.replan_rad or j == len(self.path) - 1:",
               "if j == len(self.path) - 1:"),),
             ("test/unit/test_dagger.py::test_labels_from_states_the_policy_drove_off_to_still_lead_to_the_ideal_view",)),
    Mutation("dagger_noise_off", "hvp collect --dagger --noise runs the policy without its noise",
             (("src/harvest_view_planning/experiments/dagger.py", "if self.noise.active and np.any(twist):", "if False:"),),
             ("test/unit/test_dagger.py::test_noise_perturbs_the_executed_commands_seeded_never_the_labels",)),
    # ----------------------------------------------------------------- report figures
    Mutation("stop_gain_reads_reached", "the closed-loop gain on stopped at ideal computed from reached instead",
             (("src/harvest_view_planning/experiments/report.py", '_gain(live, frozen, "stopped_at_ideal")',
               '_gain(live, frozen, "success")'),),
             ("test/unit/test_closed_loop.py::test_the_ablation_table_gives_the_closed_loop_gain_on_shared_scenes",)),
    Mutation("visible_loss_keeps_unknown", "samples without a known visible fraction (NaN) enter its loss",
             (("src/harvest_view_planning/act/policy.py", "known = torch.isfinite(target)",
               "known = torch.ones_like(target, dtype=torch.bool)"),),
             ("test/unit/test_act.py::test_the_visible_fraction_loss_is_a_soft_cross_entropy_over_known_fractions",)),
    Mutation("head_only_batchnorm_trains", "training the done head alone leaves the backbone in train mode: its "
             "batch-norm statistics drift and the motion changes",
             (("src/harvest_view_planning/act/policy.py", "            self.model.eval()\n            self.model.done_head.train()\n",
               "            pass\n"),),
             ("test/unit/test_closed_loop.py::test_training_the_done_head_alone_leaves_the_motion_bit_for_bit",)),
    Mutation("head_only_trains_all", "training the done head alone updates every weight",
             (("src/harvest_view_planning/act/policy.py",
               'return list(self.model.done_head.parameters())', "return list(self.parameters())"),),
             ("test/unit/test_closed_loop.py::test_training_the_done_head_alone_leaves_the_motion_bit_for_bit",)),
    Mutation("head_only_ddp_freeze_late", "parameters frozen after DDP wraps the policy (its reduction then waits "
             "for gradients that never come)",
             (("src/harvest_view_planning/act/train.py",
               "        trained = {id(p) for p in policy.trainable_parameters()}\n        for p in policy.parameters():\n"
               "            p.requires_grad_(id(p) in trained)  # frozen: no gradient, and AdamW never sees it\n        model = policy\n",
               "        model = policy\n"),
              ("src/harvest_view_planning/act/train.py", "        optimizer = torch.optim.AdamW(\n",
               "        trained = {id(p) for p in policy.trainable_parameters()}\n        for p in policy.parameters():\n"
               "            p.requires_grad_(id(p) in trained)\n        optimizer = torch.optim.AdamW(\n")),
             ("test/unit/test_ddp.py::test_two_cpu_ranks_train_the_done_head_alone",)),
    Mutation("new_head_keeps_last_layer", "a done head of another input keeps the init's layers whose shape fits",
             (("src/harvest_view_planning/act/train.py",
               "if any(k not in own or k not in state or own[k].shape != state[k].shape for k in head):",
               "if False:\n                    pass\n                state = {k: v for k, v in state.items() if not k.startswith(\"done_head.\") or own[k].shape == v.shape}\n"
               "                state.update({k: own[k] for k in head if k not in state})\n                if False:"),),
             ("test/unit/test_closed_loop.py::test_training_the_done_head_alone_leaves_the_motion_bit_for_bit",)),
    Mutation("creep_floor_ungated", "the creep floor also pushes a policy whose view looks ideal",
             (("src/harvest_view_planning/act/policy.py",
               "if floor > 0 and (p_done is None or p_done <= self.config.done_threshold):", "if floor > 0:"),),
             ("test/unit/test_closed_loop.py::test_a_creep_is_scaled_up_to_the_floor_while_the_view_does_not_look_ideal",)),
    Mutation("crop_occlusion_confounded", "with --crop all each crop meets one occlusion level only (crop k: level k % 3)",
             (("src/harvest_view_planning/world/sceneplan.py", 'turn = i // n if self.crop == "all" else i', "turn = i"),),
             ("test/unit/test_evaluate.py::test_every_crop_meets_every_occlusion_level_with_crop_all",)),
    Mutation("eval_renders_config_size", "a policy of a larger input size is evaluated on the camera config's "
             "smaller images, enlarged: not what it was trained on",
             (("src/harvest_view_planning/experiments/evaluate.py", "image_size=observation_size(planner)))",
               "image_size=None))"),),
             ("test/unit/test_image_size.py::test_evaluation_shows_a_larger_policy_images_rendered_at_its_size",)),
    Mutation("collect_image_size_ignored", "hvp collect --image-size records at the camera config's size",
             (("src/harvest_view_planning/experiments/collect.py", "image_size=spec.image_size))", "image_size=None))"),),
             ("test/unit/test_image_size.py::test_hvp_collect_image_size_records_the_same_demonstration_at_that_size",)),
]
