"""scripts/ship_checkpoint: the stop-rule values set, every tensor kept, and where it came from."""
import subprocess
import sys
from pathlib import Path

import torch

from harvest_view_planning.act.config import ACTConfig
from harvest_view_planning.act.policy import ACTPolicy, load_checkpoint, save_checkpoint

ROOT = Path(__file__).resolve().parents[2]
SMALL = dict(backbone_width=4, hidden_dim=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1,
             n_vae_encoder_layers=1, feedforward_dim=32, latent_dim=4, image_width=32, image_height=24, done_head=True)


def _ship(*args):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "ship_checkpoint"), *map(str, args)], check=True,
                   capture_output=True)


def test_shipping_sets_the_rule_keeps_the_weights_and_shipping_onto_itself_adds_to_its_changes(tmp_path):
    torch.manual_seed(0)
    trained = save_checkpoint(tmp_path / "run" / "policy_last.pt", ACTPolicy(ACTConfig(**SMALL)), extra={"step": 7})
    shipped = tmp_path / "models" / "act.pt"
    _ship(trained, shipped, "done_threshold=0.6", "done_patience=4")
    _ship(shipped, shipped, "refusal_hold_steps=4")
    policy, original = load_checkpoint(shipped), load_checkpoint(trained)
    assert (policy.config.done_threshold, policy.config.done_patience, policy.config.refusal_hold_steps) == (0.6, 4, 4)
    assert policy.extra["shipped_from"] == str(trained)  # the trained run, not the shipped file itself
    assert policy.extra["shipped_changes"] == {"done_threshold": 0.6, "done_patience": 4, "refusal_hold_steps": 4}
    assert policy.extra["step"] == 7
    for a, b in zip(policy.model.state_dict().values(), original.model.state_dict().values()):
        assert torch.equal(a, b)
    # what make model writes in one go is the same checkpoint
    again = tmp_path / "again.pt"
    _ship(trained, again, "done_threshold=0.6", "done_patience=4", "refusal_hold_steps=4")
    remade = load_checkpoint(again)
    assert remade.config == policy.config and remade.extra["shipped_changes"] == policy.extra["shipped_changes"]
