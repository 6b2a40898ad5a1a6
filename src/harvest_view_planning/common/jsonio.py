"""JSON and messages as the project writes them: NaN and infinities (not JSON) become null,
numpy arrays and scalars their plain values; ``hvp``'s one JSON object on stdout and its
human-readable lines on stderr."""
from __future__ import annotations

import json
import sys
from pathlib import PurePath

import numpy as np


def finite(obj):
    """``obj`` with every non-finite float (NaN, inf) replaced by None, recursively."""
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def plain(o):
    """A numpy array or scalar, or a path, as the plain value it stands for (``json.dumps``'s
    ``default``); TypeError for anything else."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, PurePath):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _plain_or_str(o):
    try:
        return plain(o)
    except TypeError:
        return str(o)


def dumps(obj, default=_plain_or_str, **kwargs) -> str:
    """Strict JSON of ``obj``: numpy values as :func:`plain` gives them, other objects through
    ``default`` (str), then non-finite floats (numpy's too) as null."""
    return json.dumps(finite(json.loads(json.dumps(obj, default=default))), allow_nan=False, **kwargs)


def print_json(obj) -> None:
    """``obj`` as one line of strict JSON on stdout (``--json``: the command's one result)."""
    sys.stdout.write(dumps(obj, default=plain) + "\n")
    sys.stdout.flush()


def info(msg: str) -> None:
    """A human-readable line on stderr (progress and messages; stdout is kept for results)."""
    print(msg, file=sys.stderr, flush=True)
