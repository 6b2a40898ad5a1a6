"""Observations at a policy's own input size: `hvp collect --image-size` records demonstrations at
it, and evaluation, DAgger and recovery collection render for a policy larger than the camera
config's policy size at that size; a smaller policy still gets the config's size and resizes it
down, as its training resized its demonstrations."""
import h5py
import numpy as np
import pytest
import torch

from harvest_view_planning.act.config import ACTConfig
from harvest_view_planning.act.policy import ACTPolicy, save_checkpoint
from harvest_view_planning.episodes.episode import RunnerConfig, observation_size
from harvest_view_planning.errors import ConfigError
from harvest_view_planning.experiments.collect import CollectSpec

SMALL = dict(backbone_width=4, hidden_dim=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1,
             n_vae_encoder_layers=1, feedforward_dim=32, latent_dim=4)
LARGER = (160, 120)  # than config/sim.yaml's 128x96 policy size


def _checkpoint(tmp_path, width, height):
    torch.manual_seed(0)
    policy = ACTPolicy(ACTConfig(**SMALL, image_width=width, image_height=height)).eval()
    return str(save_checkpoint(tmp_path / f"policy_{width}x{height}.pt", policy))


def _image_sizes(folder):
    """(width, height) of every recorded episode's images, from the arrays themselves."""
    sizes = set()
    for path in sorted(folder.glob("*.hdf5")):
        with h5py.File(path) as f:
            images = f["observations/images"]  # (T, H, W, 4): RGB and depth
            sizes.add((images.shape[2], images.shape[1]))
    return sizes


def test_a_policy_larger_than_the_camera_configs_size_is_rendered_at_its_own():
    class Sized:
        def __init__(self, size):
            self.image_size = size
    assert observation_size(Sized(LARGER)) == LARGER
    assert observation_size(Sized((128, 96))) is None  # the config's size: nothing to change
    assert observation_size(Sized((32, 24))) is None  # smaller: resized down from the config's
    assert observation_size(object()) is None  # a planner without an input size (expert, RVP)


@pytest.mark.parametrize("size", [(8, 6), (0, 96), (128,), ("128", "96")])
def test_a_bad_image_size_is_refused(size):
    with pytest.raises((ConfigError, ValueError)):
        RunnerConfig(image_size=size)


@pytest.mark.parametrize("policy_size, seen", [(LARGER, LARGER), ((32, 24), (128, 96))])
def test_evaluation_shows_a_larger_policy_images_rendered_at_its_size(tmp_path, policy_size, seen):
    from harvest_view_planning.experiments.evaluate import EvalSpec, evaluate
    shapes = []
    evaluate(EvalSpec(planner="act", checkpoint=_checkpoint(tmp_path, *policy_size), scenes=1, max_steps=2,
                      occlusion="medium", record_images=True),
             progress=False, on_episode=lambda ep, sim: shapes.append((ep.rgb.shape[2], ep.rgb.shape[1])))
    assert shapes == [seen]


def test_tune_stop_records_its_rollouts_at_the_policys_size(tmp_path, monkeypatch):
    import harvest_view_planning.experiments.evaluate as evaluation
    from harvest_view_planning.experiments.stoptune import record
    torch.manual_seed(0)
    policy = ACTPolicy(ACTConfig(**SMALL, image_width=LARGER[0], image_height=LARGER[1], done_head=True)).eval()
    seen, real = [], evaluation.evaluate

    def spied(spec, on_episode=None, **kw):  # the real evaluation, its episodes' image size noted
        def note(ep, sim):
            seen.append((ep.metadata["image_width"], ep.metadata["image_height"]))
            if on_episode is not None:  # tune-stop records through its hook, not on_episode
                on_episode(ep, sim)
        return real(spec, on_episode=note, **kw)
    monkeypatch.setattr(evaluation, "evaluate", spied)
    (rollout,) = record(str(save_checkpoint(tmp_path / "done.pt", policy)), scenes=1, max_steps=2, progress=False)
    assert seen == [LARGER] and len(rollout.p_done) == 2


def test_dagger_and_recovery_record_at_their_policys_size(tmp_path):
    from harvest_view_planning.experiments.dagger import collect_dagger
    from harvest_view_planning.experiments.recovery import collect_recovery
    ckpt = _checkpoint(tmp_path, *LARGER)
    collect_dagger(CollectSpec(episodes=1, seed=400, max_steps=3, out=tmp_path / "dagger"), ckpt, progress=False)
    assert _image_sizes(tmp_path / "dagger") == {LARGER}
    summary = collect_recovery(CollectSpec(episodes=1, seed=401, takeover_max_step=3, out=tmp_path / "recovery"),
                               ckpt, progress=False)
    assert summary["written"] == 1, summary
    assert _image_sizes(tmp_path / "recovery") == {LARGER}


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """One DART demonstration of train scene 3 through `hvp collect`, at the default size and at 64x48."""
    from harvest_view_planning.cli import main
    out = tmp_path_factory.mktemp("collect")
    run = ["collect", "--episodes", "1", "--seed", "3", "--noise", "1.5", "--goal-depth", "0.3", "--occlusion", "medium"]
    assert main([*run, "--out", str(out / "default")]) == 0
    assert main([*run, "--image-size", "64x48", "--out", str(out / "small")]) == 0
    return out


def test_hvp_collect_image_size_records_the_same_demonstration_at_that_size(collected):
    assert _image_sizes(collected / "default") == {(128, 96)}
    assert _image_sizes(collected / "small") == {(64, 48)}
    (a,), (b,) = sorted((collected / "default").glob("*.hdf5")), sorted((collected / "small").glob("*.hdf5"))
    with h5py.File(a) as fa, h5py.File(b) as fb:  # the expert does not look at the images
        np.testing.assert_array_equal(fa["action"][()], fb["action"][()])
        np.testing.assert_array_equal(fa["command"][()], fb["command"][()])
        assert (fb.attrs["image_width"], fb.attrs["image_height"]) == (64, 48)


@pytest.mark.parametrize("policy_size, warned", [((96, 72), True), ((32, 24), False)])
def test_training_on_demonstrations_smaller_than_the_policy_warns(collected, tmp_path, capsys, policy_size, warned):
    from harvest_view_planning.act.train import train
    w, h = policy_size
    train(collected / "small", tmp_path / "run", ACTConfig(**SMALL, image_width=w, image_height=h, batch_size=4,
                                                           val_fraction=0.0, steps=1), progress=False)
    err = capsys.readouterr().err
    assert ("hvp collect --image-size 96x72" in err) == warned, err


@pytest.mark.parametrize("args, message", [
    (["--image-size", "192"], "expected WIDTHxHEIGHT"),
    (["--image-size", "8x6"], "must be in 16..4096"),
])
def test_hvp_collect_refuses_a_bad_image_size(tmp_path, capsys, args, message):
    from harvest_view_planning.cli import main
    with pytest.raises(SystemExit) as exit_:
        main(["collect", "--episodes", "1", "--out", str(tmp_path), *args])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize("mode", [["--dagger", "x.pt"], ["--recovery", "x.pt"], ["--ros"]])
def test_hvp_collect_image_size_is_refused_where_the_size_is_not_its_to_set(tmp_path, capsys, mode):
    from harvest_view_planning.cli import main
    assert main(["collect", "--episodes", "1", "--image-size", "192x144", "--out", str(tmp_path), *mode]) == 1
    assert "--image-size" in capsys.readouterr().err


@pytest.mark.parametrize("extra, size", [([], LARGER), (["--width", "640"], (640, 480)), (["--height", "240"], (320, 240)),
                                         (["--planner", "rvp"], (128, 96))])
def test_evaluate_through_ros_publishes_what_the_in_process_runner_renders(tmp_path, extra, size):
    from harvest_view_planning.cli import build_parser, ros_image_size
    args = build_parser().parse_args(["evaluate", "--ros", "--checkpoint", _checkpoint(tmp_path, *LARGER), *extra])
    assert ros_image_size(args) == size


def test_evaluate_through_ros_publishes_128x96_for_the_shipped_policy():
    from harvest_view_planning.act.shipped import shipped_checkpoint
    from harvest_view_planning.cli import build_parser, ros_image_size
    args = build_parser().parse_args(["evaluate", "--ros", "--checkpoint", str(shipped_checkpoint())])
    assert ros_image_size(args) == (128, 96)
