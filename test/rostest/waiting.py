"""What the rostest nodes share: awaiting a condition on the wall clock (a node script's own
folder is on sys.path when rostest runs it; pytest collects only test_*.py, so not this)."""
import time


def wait_until(condition, timeout=60.0, what="condition"):
    """Wait (wall clock) until ``condition()`` holds; fail naming ``what`` otherwise."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)
