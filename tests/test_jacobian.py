"""The contact Jacobian against central finite differences of the contact positions."""

from __future__ import annotations

import numpy as np
import pytest

from graspmatch.hand import N_DOF, HandModel, HandParams

STEP = 1e-6  # rad


def _random_pose(hand: HandModel, rng: np.random.Generator) -> np.ndarray:
    lim = hand.joint_limits
    return rng.uniform(lim[:, 0], lim[:, 1])


def _fd_jacobian(hand: HandModel, q: np.ndarray) -> np.ndarray:
    J = np.zeros((len(hand.contact_points), 3, N_DOF))
    for j in range(N_DOF):
        dq = np.zeros(N_DOF)
        dq[j] = STEP
        J[:, :, j] = (hand.contact_positions(q + dq) - hand.contact_positions(q - dq)) / (2 * STEP)
    return J


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_contact_jacobian_matches_finite_differences(side: str, seed: int) -> None:
    hand = HandModel(HandParams(side=side))
    q = _random_pose(hand, np.random.default_rng(seed))
    J = hand.contact_jacobian(q)
    J_fd = _fd_jacobian(hand, q)
    assert J.shape == (38, 3, N_DOF)
    moving = np.linalg.norm(J, axis=(1, 2)) > 0
    assert moving.sum() == 24  # finger and thumb points; the 14 palm points do not move
    rel = np.linalg.norm(J - J_fd, axis=(1, 2))[moving] / np.linalg.norm(J, axis=(1, 2))[moving]
    assert rel.max() < 1e-5
    # palm points: zero Jacobian, and finite differences agree
    assert np.abs(J_fd[~moving]).max() < 1e-9


def test_world_jacobian_is_rotated_hand_jacobian() -> None:
    """J_world = R_world_object @ R_object_hand @ J_hand, checked on world positions."""
    hand = HandModel()
    rng = np.random.default_rng(7)
    q = _random_pose(hand, rng)

    def rot(v: np.ndarray) -> np.ndarray:
        a = np.linalg.norm(v)
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / a
        return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K

    R_oh, o = rot(rng.normal(size=3)), rng.normal(size=3) * 0.1
    R_wo = rot(rng.normal(size=3))
    ids = np.array([0, 4, 19, 21])

    def p_world(qq: np.ndarray) -> np.ndarray:
        return (hand.contact_positions(qq, ids) @ R_oh.T + o) @ R_wo.T

    J_world = np.einsum("ij,njd->nid", R_wo @ R_oh, hand.contact_jacobian(q, ids))
    for j in range(N_DOF):
        dq = np.zeros(N_DOF)
        dq[j] = STEP
        fd = (p_world(q + dq) - p_world(q - dq)) / (2 * STEP)
        assert np.allclose(fd, J_world[:, :, j], atol=1e-9)
