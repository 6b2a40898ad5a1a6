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
