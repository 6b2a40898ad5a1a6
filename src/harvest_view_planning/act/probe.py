"""What the live image stream is worth to a policy on its held-out demonstrations: offline, in
seconds, before any rollout.

On each held-out sample the policy's first action is compared with the expert's label (L1 on
normalised actions, as training's loss) when the policy is given

- ``live``: the sample's own frame and Δp (what validation scores);
- ``first_frame``: the episode's first frame, Δp live (``--ablate frozen-image``, offline);
- ``image_only``: its own frame, Δp zero (what Δp dropout trains for, and a refused step shows);

and, for scale, ``dp_linear``: a least-squares fit of the label on Δp alone (fitted on the
training samples), the copy-the-last-action shortcut at its best. Samples from ``from_step`` on
are scored (at step 0 the first frame is the live one). A policy that servos on the image is
much better ``live`` than with the ``first_frame``; one no better ``live`` than ``dp_linear``
reads little from the frames that Δp does not already say.
"""
from __future__ import annotations

import numpy as np
import torch


#: Samples before this step are not scored (at step 0 the first frame is the live frame).
FROM_STEP = 3


def _first_rows(dataset) -> np.ndarray:
    """For each sample, the row of its episode's step 0."""
    first = {}
    for row, (ep, step) in enumerate(zip(dataset.episode, dataset.step)):
        if step == 0:
            first[int(ep)] = row
    return np.array([first[int(ep)] for ep in dataset.episode], int)


@torch.no_grad()
def _first_actions(policy, dataset, image_rows: np.ndarray, dp_rows: np.ndarray, zero_dp: bool,
                   batch_size: int) -> np.ndarray:
    """(N, 6) normalised first actions for the images of ``image_rows`` and the Δp of ``dp_rows``."""
    device = policy.device
    out = []
    for s in range(0, len(image_rows), batch_size):
        image = dataset.batch(image_rows[s:s + batch_size], device)["image"]
        dp = torch.from_numpy(dataset.delta_pose[dp_rows[s:s + batch_size]]).to(device)  # as batch() gives it
        dp = policy._norm_delta_pose(policy._delta_pose_input(torch.zeros_like(dp) if zero_dp else dp))
        z = torch.zeros(len(dp), policy.config.latent_dim, device=device)
        out.append(policy.model.decode_all(image, dp, z, aux=False)[0][:, 0].cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 6), np.float32)


def demo_fit(policy, val_set, fit_set, from_step: int = FROM_STEP, batch_size: int = 64) -> dict | None:
    """The figures of the module docstring on ``val_set`` (a ChunkDataset of held-out episodes);
    ``dp_linear`` is fitted on ``fit_set`` (the training samples). None when no held-out sample
    is at ``from_step`` or later."""
    scored = np.flatnonzero(np.asarray(val_set.step) >= from_step)
    if not len(scored):
        return None
    was_training = policy.training
    policy.eval()
    try:
        def label(ds, rows):
            return policy._norm_action(torch.from_numpy(ds.action[rows, 0]).to(policy.device)).cpu().numpy()

        y = label(val_set, scored)
        first = _first_rows(val_set)[scored]
        preds = {"live": _first_actions(policy, val_set, scored, scored, False, batch_size),
                 "first_frame": _first_actions(policy, val_set, first, scored, False, batch_size),
                 "image_only": _first_actions(policy, val_set, scored, scored, True, batch_size)}
    finally:
        policy.train(was_training)
    rows = np.arange(len(fit_set))
    x_fit = np.c_[fit_set.delta_pose[rows], np.ones(len(rows))]
    w = np.linalg.lstsq(x_fit, label(fit_set, rows), rcond=None)[0]  # (7, 6)
    preds["dp_linear"] = np.c_[val_set.delta_pose[scored], np.ones(len(scored))] @ w
    out = {f"l1_{k}": round(float(np.abs(p - y).mean()), 4) for k, p in preds.items()}
    return {**out, "from_step": int(from_step), "samples": int(len(scored)),
            "first_frame_minus_live": round(out["l1_first_frame"] - out["l1_live"], 4)}


def describe(fit: dict | None) -> str:
    """One line for hvp train's report."""
    if fit is None:
        return "demo fit: no held-out sample past the first steps"
    return (f"held-out demo L1 from step {fit['from_step']} ({fit['samples']} samples): live {fit['l1_live']:.3f}, "
            f"first frame {fit['l1_first_frame']:.3f}, dp zero {fit['l1_image_only']:.3f}; "
            f"a linear fit on dp alone {fit['l1_dp_linear']:.3f}")

