"""What the rostest nodes share: awaiting a condition on the wall clock (a node script's own
folder is on sys.path when rostest runs it; pytest collects only test_*.py, so not this)."""
import time

import rospy


def wait_until(condition, timeout=60.0, what="condition"):
    """Wait (wall clock) until ``condition()`` holds; fail naming ``what`` otherwise, or at once
    when the node is shut down (the timeout only guards against a hang)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline or rospy.is_shutdown():
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)
