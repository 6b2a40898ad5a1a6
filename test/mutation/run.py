"""Mutation check: break a guard on purpose and see that the tests named for it fail.

    ./env.sh python test/mutation/run.py            # every mutation in mutations.py
    ./env.sh python test/mutation/run.py clamp_off  # some of them, by name
    ./env.sh python test/mutation/run.py --list

The tree as git sees it (``git ls-files``: tracked and untracked-but-not-ignored files, as they
are in the working tree) is copied to a scratch folder; each mutation replaces exact text there,
runs only its tests with the scratch package first on the path (``PYTHONPATH=<scratch>/src``,
checked before anything runs), and restores the text. A mutation is *killed* when its tests fail,
*survived* when they pass. First the tests of all selected mutations run once unmutated: a test
that already fails would kill everything and prove nothing.

Exit status 0 only when every mutation was killed; 1 when one survived, its text no longer
matches the source (the mutation is stale: update mutations.py), or the unmutated tests fail.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mutations import MUTATIONS, Mutation

ROOT = Path(__file__).resolve().parents[2]


def copy_tree(dest: Path) -> None:
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            check=True, capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, listed):
        src = ROOT / rel
        if src.is_file():  # a tracked file deleted in the working tree is skipped
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    # The messages catkin generated (not sources under test): ROS-tier tests can import them there.
    devel = ROOT / ".catkin_ws" / "devel" / "lib" / "python3" / "dist-packages" / "harvest_view_planning"
    for kind in ("msg", "srv"):
        if (devel / kind).is_dir():
            shutil.copytree(devel / kind, dest / "src" / "harvest_view_planning" / kind)


def scratch_env(scratch: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(scratch / "src"), env.get("PYTHONPATH", "")])
    env["HVP_ROOT"] = str(scratch)
    # rostest and roslaunch find the package (launch files, scripts) in the scratch copy only:
    # not through the catkin workspace either, whose devel space points at the real tree
    # (Debian's ROS packages are found in /usr/share whatever the paths say).
    env["ROS_PACKAGE_PATH"] = str(scratch)
    workspace = str(ROOT / ".catkin_ws")
    env["CMAKE_PREFIX_PATH"] = os.pathsep.join(p for p in env.get("CMAKE_PREFIX_PATH", "").split(os.pathsep)
                                               if p and not p.startswith(workspace))
    # A mutation and its restore can leave a source file with the same size and mtime second as
    # the cached bytecode of the other version: never cache, so every run compiles what is there.
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def check_imports_scratch(scratch: Path, env: dict) -> None:
    probe = "import harvest_view_planning as h; print(h.PACKAGE_ROOT)"
    out = subprocess.run([sys.executable, "-c", probe], cwd=scratch, env=env, capture_output=True, text=True)
    root = out.stdout.strip()
    if out.returncode != 0 or Path(root).resolve() != scratch.resolve():
        sys.exit(f"mutation: the scratch copy is not what gets imported (package root {root!r}, "
                 f"expected {scratch}): {out.stderr.strip()}")
    probe = "import rospkg; print(rospkg.RosPack().get_path('harvest_view_planning'))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=scratch, env=env, capture_output=True, text=True)
    if out.returncode == 0 and Path(out.stdout.strip()).resolve() != scratch.resolve():
        sys.exit(f"mutation: roslaunch would find the package at {out.stdout.strip()!r}, not in the scratch copy "
                 f"{scratch}")


def pytest(scratch: Path, env: dict, tests, timeout_s: float) -> tuple[str, float, str]:
    """Run ``tests`` in the scratch copy: ('pass' | 'fail' | 'timeout', seconds, output tail)."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "--no-header", "-p", "no:cacheprovider", *tests]
    t0 = time.monotonic()
    try:
        out = subprocess.run(cmd, cwd=scratch, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as err:
        return "timeout", time.monotonic() - t0, str(err.stdout or "")
    result = "pass" if out.returncode == 0 else "fail"
    if out.returncode not in (0, 1):  # 2: interrupted or a collection error, 4: bad usage, 5: no tests
        result = f"error {out.returncode}"
    return result, time.monotonic() - t0, out.stdout + out.stderr


def failed_tests(output: str) -> list[str]:
    """The node ids pytest's short summary (-ra) lists as FAILED or ERROR."""
    return [line.split(" ", 1)[1].split(" - ")[0] for line in output.splitlines()
            if line.startswith(("FAILED ", "ERROR "))]


def apply(scratch: Path, mutation: Mutation) -> dict[Path, str] | str:
    """Apply ``mutation``'s edits; returns the original texts, or why it no longer applies."""
    originals: dict[Path, str] = {}
    for rel, old, new in mutation.edits:
        path = scratch / rel
        current = path.read_text()
        count = current.count(old)
        if count != 1:
            restore(originals)
            return f"{rel}: the text to replace occurs {count} times (expected once): {old.strip()[:60]!r}"
        originals.setdefault(path, current)
        path.write_text(current.replace(old, new))
    return originals


def restore(originals: dict[Path, str]) -> None:
    for path, text in originals.items():
        path.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="mutations to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutations and their tests")
    parser.add_argument("-v", "--verbose", action="store_true", help="show how each killed mutation failed")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per pytest run (default 300)")
    args = parser.parse_args(argv)
    by_name = {m.name: m for m in MUTATIONS}
    unknown = [n for n in args.names if n not in by_name]
    if unknown:
        parser.error(f"unknown mutation(s) {', '.join(unknown)}; see --list")
    chosen = [by_name[n] for n in args.names] if args.names else MUTATIONS
    if args.list:
        for m in chosen:
            print(f"{m.name}: {m.what}\n    " + "\n    ".join(m.tests))
        return 0
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="hvp-mutation-") as tmp:
        scratch = Path(tmp)
        copy_tree(scratch)
        env = scratch_env(scratch)
        check_imports_scratch(scratch, env)
        tests = list(dict.fromkeys(t for m in chosen for t in m.tests))
        base, secs, tail = pytest(scratch, env, tests, args.timeout * 2)
        print(f"unmutated: {len(tests)} test ids {base} in {secs:.0f} s", flush=True)
        if base != "pass":
            print(tail[-4000:])
            print("mutation: the tests fail without any mutation; fix them first")
            return 1
        rows = []
        for m in chosen:
            originals = apply(scratch, m)
            if isinstance(originals, str):
                rows.append((m.name, "STALE", 0.0, originals))
                print(f"{m.name:<30} STALE     {originals}", flush=True)
                continue
            try:
                result, secs, tail = pytest(scratch, env, m.tests, args.timeout)
            finally:
                restore(originals)
            status = "survived" if result == "pass" else "killed"
            note = " ".join([*([] if result in ("pass", "fail") else [result]), *(failed_tests(tail)[:1])])
            rows.append((m.name, status, secs, note))
            print(f"{m.name:<30} {status:<9} {secs:4.0f} s  {note}", flush=True)
            if status == "survived":
                print("    " + m.what + "\n    tests: " + " ".join(m.tests))
            if args.verbose and status == "killed":
                print(tail[-3000:])
    bad = [r for r in rows if r[1] != "killed"]
    print(f"\n{len(rows) - len(bad)} of {len(rows)} mutations killed, {sum(r[1] == 'survived' for r in rows)} survived, "
          f"{sum(r[1] == 'STALE' for r in rows)} stale; {time.monotonic() - t_start:.0f} s in all")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
