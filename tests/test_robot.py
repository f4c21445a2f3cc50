"""MDH forward kinematics and the woodworking manipulator's analytic IK."""

import numpy as np
import pytest

from woodctl.errors import TaskError
from woodctl.robot import PAPER_CHAIN, forward_kinematics, ik_woodworking

RANGES = [(0.0, 1.0), (0.0, 1.5), (-np.pi, np.pi), (-np.pi, np.pi)]


def test_fk_matches_paper_closed_form():
    """Equation (2): p_x, p_y, p_z and rows 1, 3 of R as printed (row 2 is S4, C4, 0)."""
    rng = np.random.default_rng(0)
    y, z = 0.12, 0.05
    for q in rng.uniform([0, 0, -np.pi, -np.pi], [1, 1.5, np.pi, np.pi], (50, 4)):
        d1, d2, t3, t4 = q
        S3, C3, S4, C4 = np.sin(t3), np.cos(t3), np.sin(t4), np.cos(t4)
        T = forward_kinematics(PAPER_CHAIN, q, base_offset=z, tool_offset=y)
        ref = np.array([[-S3 * C4, S3 * S4, C3, d2 + 0.2865 * C3 + y * S3 * S4],
                        [S4, C4, 0, 0.672 + y * C4],
                        [-C3 * C4, C3 * S4, -S3, d1 + z - 0.2865 * S3 + y * C3 * S4],
                        [0, 0, 0, 1]])
        np.testing.assert_allclose(T, ref, atol=1e-12)


def test_fk_batched_equals_single():
    q = np.random.default_rng(1).uniform(-1, 1, (7, 4))
    Tb = forward_kinematics(PAPER_CHAIN, q)
    for i in range(7):
        np.testing.assert_allclose(Tb[i], forward_kinematics(PAPER_CHAIN, q[i]), atol=1e-15)


@pytest.mark.parametrize("offsets", [(0.0, 0.0), (0.1, 0.2)])
def test_ik_round_trip(offsets):
    z, y = offsets
    rng = np.random.default_rng(2)
    for q in rng.uniform([0, 0, -3.1, -3.1], [1, 1.5, 3.1, 3.1], (200, 4)):
        T = forward_kinematics(PAPER_CHAIN, q, z, y)
        q2 = ik_woodworking(T, PAPER_CHAIN, z, y, RANGES)
        np.testing.assert_allclose(q2, q, atol=1e-10)


def test_ik_unreachable_orientation_names_waypoint():
    T = forward_kinematics(PAPER_CHAIN, np.array([0.5, 0.5, 0.3, 0.2]))
    R = T.copy()
    R[1, 2] = 0.3  # r23 must be 0 for this chain
    with pytest.raises(TaskError, match="waypoint 3"):
        ik_woodworking(R, label="task.waypoints_pose[2] (waypoint 3)")


def test_ik_unreachable_position_out_of_range():
    T = forward_kinematics(PAPER_CHAIN, np.array([1.4, 0.5, 0.3, 0.2]))  # d1 = 1.4 > 1.0
    with pytest.raises(TaskError, match="joint 1"):
        ik_woodworking(T, ranges=RANGES)


@pytest.mark.parametrize("q3, q4, r3, r4", [
    (4.0, 0.5, (0.0, 2 * np.pi), (-np.pi, np.pi)),          # the reported case: 4.0 rad inside [0, 2 pi]
    (0.3, 5.9, (-np.pi, np.pi), (0.0, 2 * np.pi)),
    (-4.5, -0.2, (-2 * np.pi, 0.0), (-np.pi, 0.1)),
    (7.0, 1.0, (6.0, 8.0), (0.0, 3.0)),                     # two turns away from atan2's value
])
def test_ik_takes_the_2pi_equivalent_inside_the_range(q3, q4, r3, r4):
    q = np.array([0.4, 0.9, q3, q4])
    T = forward_kinematics(PAPER_CHAIN, q)
    ranges = [(0.0, 1.0), (0.0, 1.5), r3, r4]
    q2 = ik_woodworking(T, PAPER_CHAIN, ranges=ranges)
    np.testing.assert_allclose(q2, q, atol=1e-10)
    np.testing.assert_allclose(forward_kinematics(PAPER_CHAIN, q2), T, atol=1e-12)


def test_ik_refuses_an_angle_with_no_equivalent_in_range():
    T = forward_kinematics(PAPER_CHAIN, np.array([0.4, 0.9, 2.0, 0.1]))
    with pytest.raises(TaskError, match=r"joint 3 would be 2 \(nor any 2 pi-equivalent\) outside range \[0.5, 1\]"):
        ik_woodworking(T, PAPER_CHAIN, ranges=[(0.0, 1.0), (0.0, 1.5), (0.5, 1.0), (-np.pi, np.pi)])


def test_task_pose_with_a_0_to_2pi_range(tmp_path):
    import tomllib

    from woodctl.task import DEFAULT_TASK, task_from_dict

    d = tomllib.loads(DEFAULT_TASK.read_text())
    d["robot"]["joints"][2]["range"] = [0.0, 2 * np.pi]
    wp = np.array([[0.8, 1.2, 3.141, 0.0], [0.578, 0.868, 4.0, 1.047], [0.688, 0.567, 5.5, 1.771],
                   [0.459, 0.964, 2.355, 0.754]])
    del d["task"]["waypoints"]
    d["task"]["waypoints_pose"] = [forward_kinematics(PAPER_CHAIN, q).tolist() for q in wp]
    t = task_from_dict(d, source="t.toml")
    np.testing.assert_allclose(t.waypoints, wp, atol=1e-9)
