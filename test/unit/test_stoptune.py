"""hvp tune-stop: the stop rule replayed on no-stop rollouts predicts what real episodes with that
rule do, and it tunes on validation scenes only."""
import numpy as np
import pytest

from harvest_view_planning.experiments import stoptune
from harvest_view_planning.cli import main
from harvest_view_planning.errors import HvpError
from harvest_view_planning.experiments.evaluate import EvalSpec, evaluate


def rollout(p, tw, ideal, seed=1):
    return stoptune.Rollout(seed, np.array(p, float), np.array(tw, float), np.array(ideal, bool))


def test_the_rule_fires_after_patience_steps_in_a_row_and_only_with_a_small_twist():
    r = rollout([0.9, 0.9, 0.2, 0.9, 0.9, 0.9], [0.01, 0.01, 0.01, 0.2, 0.01, 0.01], [0, 0, 0, 1, 1, 1])
    assert stoptune.stop_step(r, 0.8, 2, 0.0) == 1  # the first two steps already
    assert stoptune.stop_step(r, 0.8, 3, 0.0) == 5  # the dip at step 2 restarts the count
    assert stoptune.stop_step(r, 0.8, 2, 0.05) == 1
    assert stoptune.stop_step(r, 0.8, 2, 0.005) is None  # every step moves too fast to count
    fast = rollout([0.9] * 6, [0.2, 0.01, 0.2, 0.01, 0.01, 0.2], [0] * 6)
    assert stoptune.stop_step(fast, 0.8, 2, 0.05) == 4 and stoptune.stop_step(fast, 0.8, 2, 0.0) == 1
    assert stoptune.stop_step(r, 0.95, 1, 0.0) is None
    res = stoptune.replay([r], 0.8, 2, 0.0)  # stops at step 1, before the ideal view at 3
    assert (res.stopped, res.stopped_at_ideal, res.reached) == (1, 0, 0)
    res = stoptune.replay([r], 0.8, 3, 0.0)
    assert (res.stopped, res.stopped_at_ideal, res.reached) == (1, 1, 1)
    assert res.mean_time_to_stop_s == pytest.approx(0.5)
    res = stoptune.replay([r], 0.95, 1, 0.0)  # never stops: reached counts the whole budget
    assert (res.stopped, res.stopped_at_ideal, res.reached) == (0, 0, 1)
    res = stoptune.replay([r], 0.8, 2, 0.0, run_on=2)  # fires at step 1, drives on into the ideal view at 3
    assert (res.stopped, res.stopped_at_ideal, res.reached, res.done_run_on) == (1, 1, 1, 2)
    assert stoptune.stop_step(r, 0.8, 2, 0.0, run_on=4) == 5
    assert stoptune.stop_step(r, 0.8, 2, 0.0, run_on=5) is None  # the budget ends first: no stop


def test_the_sweep_ranks_stops_at_an_ideal_view_first():
    early = rollout([0.9] * 6, [0.0] * 6, [0, 0, 0, 1, 1, 1])
    results = stoptune.sweep([early], thresholds=(0.5,), patiences=(1, 4), max_twists=(0.0,), run_ons=(0,))
    assert [r.done_patience for r in results] == [4, 1]
    assert results[0].stopped_at_ideal == 1 and results[1].stopped_at_ideal == 0


def test_tuning_on_test_scenes_is_refused():
    with pytest.raises(HvpError, match="val split only"):
        stoptune.record(None, 1, split="test")


def test_replayed_rules_match_real_episodes_with_that_rule(tmp_path):
    """Two validation scenes: the shipped checkpoint without a stop, then real episodes with the
    replay's chosen rule and with a rule that stops as early as it can; each must agree on
    when it stopped and whether the view there was ideal."""
    assert main(["tune-stop", "--scenes", "2", "--out", str(tmp_path)]) == 0
    rollouts = stoptune.load(tmp_path / "rollouts.npz")
    assert [r.seed for r in rollouts] == [900000, 900001]
    assert (tmp_path / "sweep.png").stat().st_size > 0 and "done_threshold" in (tmp_path / "sweep.md").read_text()
    for rule in ((0.5, 1, 0.0, 0), (0.8, 3, 0.05, 0), (0.5, 1, 0.0, 3)):
        summary = evaluate(EvalSpec(scenes=2, split="val", stop_overrides=dict(
            done_threshold=rule[0], done_patience=rule[1], done_max_twist=rule[2], done_run_on=rule[3])),
            progress=False)
        predicted = stoptune.replay(rollouts, *rule)
        assert summary["stopped"] == predicted.stopped
        assert summary["stopped_at_ideal"] == predicted.stopped_at_ideal
        assert summary["successes"] == predicted.reached
        if predicted.stop_times:
            assert summary["mean_time_to_stop_s"] == pytest.approx(predicted.mean_time_to_stop_s)


def test_a_missing_rollouts_file_is_a_clear_error(tmp_path):
    with pytest.raises(HvpError, match="no such rollouts file"):
        stoptune.load(tmp_path / "nothing.npz")


def test_pooled_scene_sets_are_judged_as_one(tmp_path):
    """--from twice: one rule for both sets (pepper and the nine crops share their val seeds)."""
    a = stoptune.save(tmp_path / "a.npz", [rollout([0.9] * 4, [0.0] * 4, [0, 0, 1, 1], seed=900000)])
    b = stoptune.save(tmp_path / "b.npz", [rollout([0.9] * 4, [0.0] * 4, [0, 1, 1, 1], seed=900000)])
    assert main(["tune-stop", "--from", str(a), "--from", str(b), "--out", str(tmp_path / "out"), "--json"]) == 0
    results, rollouts = stoptune.tune(tmp_path / "out", None, 0, rollouts_from=[a, b])
    assert len(rollouts) == 2 and results[0].episodes == 2 and results[0].stopped_at_ideal == 2
    one = stoptune.replay(rollouts[:1], 0.5, 1, 0.0, 1)  # stops at step 1: ideal only in b
    both = stoptune.replay(rollouts, 0.5, 1, 0.0, 1)
    assert (one.stopped_at_ideal, both.stopped_at_ideal) == (0, 1)


def test_rollouts_on_plants_that_move_are_recorded_on_moving_plants():
    """hvp tune-stop --disturbance: the same validation scene, its leaves swaying, shows the
    policy other images (a rule tuned on static scenes alone stopped worse under sway)."""
    still = stoptune.record(None, 1, max_steps=12, progress=False)
    sway = stoptune.record(None, 1, max_steps=12, progress=False, disturbance="sway")
    assert still[0].seed == sway[0].seed == 900000
    assert not np.allclose(still[0].p_done, sway[0].p_done)
