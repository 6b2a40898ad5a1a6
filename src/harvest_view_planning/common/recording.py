"""Where recorder_node puts an episode's bag: a plain name inside ``bag_dir``, never an
existing file.

A name comes from a service request (``recorder/start``), so it is untrusted: it must be one
file name, not a path (no ``/`` or ``\\``, not ``.`` or ``..``, not absolute, no control
characters, no leading ``.``). A name that is taken (``NAME.bag`` or ``NAME.bag.active`` exists) gets the first
free suffix ``NAME_1``, ``NAME_2``, …; the caller says so.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import HvpError

BAG_SUFFIX = ".bag"
ACTIVE_SUFFIX = ".active"  # a bag being written is NAME.bag.active
MAX_NAME_LEN = 200


class EpisodeNameError(HvpError, ValueError):
    """An episode name that is not a plain file name."""


def check_episode_name(name: str) -> str:
    """The episode name without a trailing ``.bag``; raises EpisodeNameError naming the fault."""
    if not isinstance(name, str) or not name:
        raise EpisodeNameError(f"episode name must be a non-empty string, got {name!r}")
    if name.endswith(BAG_SUFFIX):
        name = name[: -len(BAG_SUFFIX)]
    if "/" in name or "\\" in name or os.sep in name or (os.altsep and os.altsep in name):
        raise EpisodeNameError(f"episode name {name!r} contains a path separator; give a plain name "
                               "(bags go to the recorder's bag_dir)")
    if name.startswith("."):
        raise EpisodeNameError(f"episode name {name!r} is not allowed: '.', '..' and names starting with '.'")
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise EpisodeNameError(f"episode name {name!r} contains control characters")
    if len(name) > MAX_NAME_LEN:
        raise EpisodeNameError(f"episode name is {len(name)} characters long (max {MAX_NAME_LEN})")
    return name


def free_bag_path(bag_dir: Path, name: str) -> Path:
    """``bag_dir/NAME.bag`` or, if that or its ``.active`` file exists, the first free
    ``bag_dir/NAME_k.bag``. ``name`` must have passed :func:`check_episode_name`."""
    bag_dir = Path(bag_dir)
    k = 0
    while True:
        stem = name if k == 0 else f"{name}_{k}"
        path = bag_dir / f"{stem}{BAG_SUFFIX}"
        if not path.exists() and not Path(str(path) + ACTIVE_SUFFIX).exists():
            return path
        k += 1


def publish_bag(active: Path, wanted: Path) -> Path:
    """Move a finished ``NAME.bag.active`` to ``wanted`` without ever replacing a file: if
    ``wanted`` appeared meanwhile, the first free suffix is used. Returns the final path."""
    target = wanted
    stem = wanted.name[: -len(BAG_SUFFIX)] if wanted.name.endswith(BAG_SUFFIX) else wanted.stem
    k = 0
    while True:
        try:
            os.link(active, target)  # fails if target exists: no overwrite, no race
            os.unlink(active)
            return target
        except FileExistsError:
            k += 1
            target = wanted.with_name(f"{stem}_{k}{BAG_SUFFIX}")
        except OSError:  # no hard links on this file system: check, then rename
            if not target.exists():
                os.replace(active, target)
                return target
            k += 1
            target = wanted.with_name(f"{stem}_{k}{BAG_SUFFIX}")
