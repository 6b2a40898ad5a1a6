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


def wait_for_ik_node(pub, statuses, timeout=60.0):
    """Wait until ik_node accepts actions: a hold (zero twist, source "ready") sent every 0.2 s
    until one's IkStatus (appended to the list ``statuses`` by the caller's subscriber) says
    success. ik_node refuses every action while no controller subscribes to its trajectories,
    and sim_node subscribes only once its scene is built, after joint_states and /clock start."""
    from harvest_view_planning.arm.robot import CAMERA_FRAME
    from harvest_view_planning.msg import ViewAction

    deadline = time.monotonic() + timeout
    while not any(s.source == "ready" and s.success for s in list(statuses)):
        if time.monotonic() > deadline or rospy.is_shutdown():
            reasons = sorted({s.reason for s in statuses if s.source == "ready"})
            raise AssertionError(f"timed out waiting for ik_node to accept a hold (its refusals: {reasons})")
        msg = ViewAction()
        msg.header.stamp = rospy.Time.now()
        msg.header.frame_id = CAMERA_FRAME
        msg.duration, msg.source = 0.1, "ready"
        pub.publish(msg)
        time.sleep(0.2)
