"""Reading torch files that may come from anywhere: a checkpoint path is user input.

Files are always read with ``torch.load(..., weights_only=True)``, which refuses a pickle that
asks to import or call anything. Torch's refusal then advises re-running with
``weights_only=False`` or allow-listing what the file asks for; for a malicious file either
would run its payload, so that advice is never passed on: :func:`refusal` says what the file
is instead (not a file this package wrote), with the one fact worth knowing (what it asked for).
"""
from __future__ import annotations

import pickle
import re
from pathlib import Path

import torch

# what the weights-only unpickler names when it refuses a file ("GLOBAL os.system was not ...")
_GLOBAL = re.compile(r"Unsupported global: GLOBAL ([\w.]+)")


def load_weights_only(path: str | Path):
    """The payload of a torch file of plain tensors and values; raises what torch raises."""
    return torch.load(path, map_location="cpu", weights_only=True)


def refusal(err: BaseException) -> str:
    """Why :func:`load_weights_only` failed, in words that never advise loading the file anyway.

    Returns a clause such as ``"it asks to import and call os.system, which no file this
    package writes does; it was not loaded"`` or ``"truncated or not a torch file (...)"``.
    """
    text = str(err).strip()
    if isinstance(err, pickle.UnpicklingError) or "weights_only" in text:  # torch's refusal and its advice
        found = _GLOBAL.search(text)
        if found:
            return f"it asks to import and call {found.group(1)}, which no file this package writes does; " \
                   "it was not loaded"
        return "it holds something other than tensors and plain values, or is no torch file at all; " \
               "it was not loaded"
    detail = text.splitlines()[0] if text else type(err).__name__
    return f"truncated or not a torch file ({detail})"
