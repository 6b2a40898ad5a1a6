import numpy as np

from harvest_view_planning.common.geometry import (look_at, matrix_to_quat, quat_to_matrix, rpy_to_matrix, se3_exp,
                                            se3_log, so3_exp, so3_log)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(100):
        r = so3_exp(rng.normal(size=3) * 1.5)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-12)


def test_so3_log_near_pi():
    r = rpy_to_matrix(np.pi, 0, 0)
    np.testing.assert_allclose(np.abs(so3_log(r)), [np.pi, 0, 0], atol=1e-6)


def test_se3_exp_log_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(100):
        w = rng.normal(size=3)
        w *= min(1.0, 3.0 / np.linalg.norm(w))  # the log map returns angles in [0, pi]
        xi = np.concatenate([rng.normal(size=3) * 0.2, w])
        np.testing.assert_allclose(se3_log(se3_exp(xi)), xi, atol=1e-9)


def test_look_at_gives_optical_axes():
    t = look_at(np.array([0.0, 0, 1]), np.array([1.0, 0, 1]))
    np.testing.assert_allclose(t[:3, 2], [1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(t[:3, 0], [0, -1, 0], atol=1e-12)  # x right
    np.testing.assert_allclose(t[:3, 1], [0, 0, -1], atol=1e-12)  # y down
