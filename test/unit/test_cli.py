import json

import pytest

from harvest_view_planning.cli import main


def test_hvp_scene_json_and_pngs(tmp_path, capsys):
    assert main(["scene", "--seed", "3", "--crop", "lemon", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("visible_fraction", "in_frame", "ideal_view", "distance_m"):
        assert key in out
    assert out["visible_fraction"] < 0.6 and not out["ideal_view"]
    for name in ("rgb", "depth", "segmentation", "panel"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_hvp_fk_json(capsys):
    assert main(["fk", "0", "-1.5708", "0", "-1.5708", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["tool0"]) >= {"position", "orientation_xyzw"} and len(out["camera"]["position"]) == 3
    # Arm straight up: tool0 is a2 + a3 above the shoulder, offset by d4 and d6.
    assert out["tool0"]["position"][2] == pytest.approx(0.1625 + 0.425 + 0.3922 + 0.0997, abs=1e-3)


def test_hvp_errors_are_clear(capsys):
    assert main(["fk", "0", "0", "9", "0", "0", "0"]) == 2
    assert "outside its limits" in capsys.readouterr().err
    assert main(["scene", "--seed", "3", "--viewpoint", "500", "--out", "/tmp/hvp-unused"]) == 2
    assert "index 500 does not exist" in capsys.readouterr().err


def test_hvp_ik_json_round_trips_with_fk(capsys):
    assert main(["fk", "-0.6", "-1.9", "2.3", "-0.3", "0.9", "-1.6", "--json"]) == 0
    cam = json.loads(capsys.readouterr().out)["camera"]
    assert main(["ik", *map(str, cam["position"] + cam["orientation_xyzw"]), "--seed-joints",
                 "-0.5", "-1.8", "2.2", "-0.2", "1.0", "-1.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and out["position_error_m"] < 1e-4 and len(out["joints"]) == 6
    assert out["joints"] == pytest.approx([-0.6, -1.9, 2.3, -0.3, 0.9, -1.6], abs=1e-3)
    assert main(["ik", "3", "0", "0", "0", "0", "0", "1", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["success"] is False
