"""One factory for every planner, by name: ``hvp evaluate``, ``hvp demo``, ``hvp tune-stop``
and planner_node all build theirs here, so a name means the same planner on every path.

``act`` loads a checkpoint (the shipped one by default) and runs the policy on one thread (its
step is ~4 ms that way; two threads contending with the renderer on a 2-core machine made its
p99 exceed a second). ``camera_size`` (width, height) checks at once, not at the first image,
that such a camera can feed the policy. ``expert`` is privileged (it reads the simulator's
ground truth) and only exists in-process; pass ``allowed`` to refuse it where no simulator is.

A planner that plans on the arm's kinematics and the camera model (the RVP-style baseline)
declares ``needs_arm_model = True``; :func:`needs_arm_model` reads that capability.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError

PLANNER_NAMES = ("act", "rvp", "random", "expert")


def needs_arm_model(planner) -> bool:
    """True for a planner whose ``begin(kinematics, camera, crop, seed)`` must be called with
    the arm's kinematics and the camera's intrinsics before its first step (planner_node waits
    for camera_info and joint_states for it)."""
    return bool(getattr(planner, "needs_arm_model", False))


def make_planner(name: str, checkpoint: str | None = None, seed: int = 0, max_views: int = 50,
                 temporal_ensemble: bool | None = None, stop_overrides: dict | None = None, stop: bool = True,
                 camera_size: tuple[int, int] | None = None, allowed: tuple[str, ...] = PLANNER_NAMES,
                 expert_track_target: bool = False):
    """The planner called ``name`` (one of ``allowed``); raises ConfigError naming the choices,
    CheckpointError (with where to get one) or ObservationError (the camera cannot feed it)."""
    if name not in allowed:
        raise ConfigError(f"unknown planner {name!r}; choose {', '.join(allowed[:-1])} or {allowed[-1]}")
    if name == "expert":
        from .expert import ExpertConfig, ScriptedExpert
        return ScriptedExpert(ExpertConfig(track_target=expert_track_target))
    if name == "random":
        from .baselines import RandomPlanner
        return RandomPlanner(seed=seed)
    if name == "rvp":
        from .rvp import RvpConfig, RvpPlanner
        return RvpPlanner(RvpConfig(seed=seed, max_views=max_views))
    import torch

    from ..act.policy import ActPlanner, CheckpointError, load_checkpoint
    from ..act.shipped import GET_ONE, shipped_checkpoint
    torch.set_num_threads(1)
    path = checkpoint or shipped_checkpoint()
    try:
        policy = load_checkpoint(path)
    except CheckpointError as err:
        raise CheckpointError(f"{err}; {GET_ONE}") from err
    if stop_overrides:  # the stop rule's settings, tuned on the val split (hvp evaluate --done-threshold ...)
        policy.replace_config(**stop_overrides)
    if camera_size is not None:
        check_camera_fits(policy, str(path), *camera_size)
    return ActPlanner(policy, temporal_ensemble=temporal_ensemble, stop=stop)


def check_camera_fits(policy, path: str, width: int, height: int) -> None:
    """Raise ObservationError with the fix when images of ``width`` x ``height`` cannot be
    turned into the policy's input (0 or less: not known yet, nothing to check)."""
    from ..act.policy import ObservationError, preprocess_rgbd
    if width <= 0 or height <= 0:
        return
    try:
        preprocess_rgbd(np.zeros((height, width, 3), np.uint8), np.zeros((height, width), np.float32), policy.config)
    except ObservationError as err:
        cw, ch = policy.config.image_width, policy.config.image_height
        raise ObservationError(
            f"{path} cannot drive a {width}x{height} camera: {err}. Publish images of the policy's aspect ratio "
            f"(e.g. {cw * 5}x{ch * 5}: demo.launch width:={cw * 5} height:={ch * 5}), or train a policy on "
            f"images like yours (hvp collect, then hvp train; see the README)") from err
