"""True DAgger: the policy drives, the expert labels every state it visits."""
import numpy as np
import pytest
from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.experiments.dagger import DaggerLabeller
from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
from harvest_view_planning.planners.expert import ExpertConfig, ScriptedExpert
from harvest_view_planning.arm.motion import MotionExecutor

SCENE = SceneConfig(crop="pepper", occlusion="medium")


class _DriftThenFollow:
    """Sends ``drift`` for the first ``n`` steps (a policy wandering off), then whatever the
    labeller's expert said for the current state: executing the labels must finish the job."""

    name = "drift-then-follow"

    def __init__(self, labeller_ref, n, drift):
        self.ref, self.n, self.drift = labeller_ref, n, np.asarray(drift, float)

    def reset(self, sim, reset):
        pass

    def act(self, obs):
        return self.drift.copy() if obs.step < self.n else self.ref[0].labels[-1].copy()

    def done(self):
        return False


def _run(sim, n, drift, max_steps=60, **labeller_kw):
    ref = []
    labeller = DaggerLabeller(_DriftThenFollow(ref, n, drift), ScriptedExpert(ExpertConfig(goal_depth=0.3)),
                              **labeller_kw)
    ref.append(labeller)
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=max_steps, stop_on_success=False))
    return labeller, runner.run(labeller, 7, SCENE, 0)


def test_following_the_labels_from_the_start_reaches_an_ideal_view_and_holds_there(sim):
    labeller, ep = _run(sim, 0, np.zeros(6))
    assert ep.success and ep.metadata["stopped_at_ideal"]  # the labeller ends on its hold labels
    labels = labeller.episode_labels(ep.length)
    assert not np.any(labels[-labeller.hold_steps:])  # "hold still" where it ended
    moving = np.linalg.norm(labels[:, :3], axis=1) > 1e-4
    assert moving[:ep.metadata["success_step"]].all()  # never "hold" before the view is ideal
    assert labeller.searches == 1  # on its own path: one search, no replanning


def test_labels_from_states_the_policy_drove_off_to_still_lead_to_the_ideal_view(sim):
    drift = np.array([0.0, 0.06, 0.0, 0.0, 0.0, 0.0])  # 6 cm/s downwards in the image for 1 s
    labeller, ep = _run(sim, 10, drift, max_steps=80)
    assert ep.success and ep.metadata["stopped_at_ideal"]
    assert labeller.searches > 1  # it searched again from where the drift took the camera
    labels = labeller.episode_labels(ep.length)
    # while drifting, the executed commands were the drift and the labels were not
    np.testing.assert_allclose(ep.command[:10], np.tile(drift, (10, 1)), atol=1e-9)
    assert np.all(np.linalg.norm(labels[:10] - drift, axis=1) > 0.02)


def test_noise_perturbs_the_executed_commands_seeded_never_the_labels(sim):
    """--dagger --noise: the policy's commands are perturbed (seeded by the scene: the same
    twice), its drift is what it sent plus the noise, and the labels stay the expert's own,
    within the speed limits."""
    drift = np.array([0.0, 0.04, 0.0, 0.0, 0.0, 0.0])
    # the 8 drifting steps only: nothing below looks past them, and the expert's search from
    # where the noisy drift ends finds no path (27 s of searching the wide cone, for each run)
    runs = [_run(sim, 8, drift, max_steps=8, noise=2.0, seed=3) for _ in range(2)]
    (labeller, ep), (_, again) = runs
    np.testing.assert_array_equal(ep.command, again.command)
    off = np.linalg.norm(ep.command[:8] - drift, axis=1)
    assert np.all(off > 0) and off.mean() > 0.005  # perturbed, by about the noise's std
    plain_labeller, plain = _run(sim, 8, drift, max_steps=8)
    np.testing.assert_allclose(plain.command[:8], np.tile(drift, (8, 1)), atol=1e-12)
    labels = [lab for lab in labeller.labels if lab is not None]
    assert len(labels) >= 8 and all(np.linalg.norm(lab[:3]) <= 0.1 + 1e-9 for lab in labels)
    assert not any(np.allclose(lab, c) for lab, c in zip(labels, ep.command))  # executed is not learned


def test_an_ideal_view_off_the_experts_path_is_labelled_hold_still_without_a_new_search(sim):
    labeller, ep = _run(sim, 0, np.zeros(6))
    assert sim.visibility().ideal_view  # the camera is still where the episode ended
    far = labeller.path[-1].copy()
    far[:3, 3] += [0.0, 0.0, 0.1]
    labeller.path = [far, far]  # a path 10 cm from here: off it
    searches = labeller.searches
    assert not np.any(labeller.label(ep.length))
    assert labeller.searches == searches


@pytest.fixture(scope="module")
def dagger_folder(tmp_path_factory):
    """One DAgger episode of the shipped policy on train scene 400."""
    from harvest_view_planning.act.shipped import shipped_checkpoint
    from harvest_view_planning.experiments.collect import CollectSpec
    from harvest_view_planning.experiments.dagger import collect_dagger
    out = tmp_path_factory.mktemp("dagger")
    summary = collect_dagger(CollectSpec(episodes=1, seed=400, goal_depth=0.3, out=out),
                             str(shipped_checkpoint()), progress=False)
    return out, summary


def test_hvp_collect_dagger_writes_the_policys_states_with_the_experts_labels(dagger_folder):
    from harvest_view_planning.episodes.dataset import load_dataset
    folder, summary = dagger_folder
    assert summary["written"] == 1 and summary["expert_searches"] >= 1
    (ep,) = load_dataset(folder)  # kept for training whatever the policy did
    assert ep.metadata["expert_labels_every_step"] and ep.metadata["demonstrator"] == "act-dagger"
    import h5py
    with h5py.File(next(folder.glob("*.hdf5"))) as f:
        executed = f["command"][()]
    # the labels are the expert's, not the policy's executed commands
    assert np.max(np.abs(ep.action[:-1] - executed[:-1])) > 0.01
    assert ep.ideal_view is not None and len(ep.ideal_view) == len(ep.action)


def test_without_dagger_action_labels_a_dagger_episode_trains_the_done_head_only(dagger_folder):
    from harvest_view_planning.act.config import ACTConfig
    from harvest_view_planning.act.train import ChunkDataset
    from harvest_view_planning.episodes.dataset import load_dataset
    eps = load_dataset(dagger_folder[0])
    both = ChunkDataset(eps, ACTConfig(done_head=True))
    done_only = ChunkDataset(eps, ACTConfig(done_head=True, dagger_action_labels=False))
    assert not both.is_pad[:, 0].any()  # the first entry of every chunk is a real label
    assert done_only.is_pad.all()  # every action label masked out
    np.testing.assert_array_equal(done_only.done, both.done)  # the done labels stay
    assert done_only.done.any() and not done_only.done.all()
