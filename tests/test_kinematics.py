"""Panda kinematics: FK agrees with ManiSkill's TCP, IK round trips, Euler convention matches pd_ee_pose."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from camp.kinematics import PandaKinematics, euler_xyz_to_matrix, matrix_to_euler_xyz

HOME = np.array([0.0, np.pi / 8, 0.0, -np.pi * 5 / 8, 0.0, np.pi * 3 / 4, np.pi / 4])


@pytest.fixture(scope="module")
def kin():
    return PandaKinematics()


def random_q(kin, n, seed, margin=0.2):
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.lower.numpy() + margin, kin.upper.numpy() - margin, size=(n, 7))


def rot_angle(qa, qb):
    """Angle between two quaternion arrays (radians)."""
    qa, qb = np.broadcast_arrays(np.asarray(qa, float), np.asarray(qb, float))
    w1, v1, w2, v2 = qa[..., :1], qa[..., 1:], qb[..., :1], qb[..., 1:]
    # relative rotation conj(qa) * qb; atan2 keeps small angles accurate (arccos does not)
    w = w1 * w2 + np.sum(v1 * v2, -1, keepdims=True)
    v = w1 * v2 - w2 * v1 - np.cross(v1, v2)
    return 2 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w[..., 0]))


def test_fk_home_pose(kin):
    p, q = kin.fk(HOME)
    np.testing.assert_allclose(p, [0.615, 0.0, 0.1698], atol=1e-3)  # TCP pointing down in front of the base
    assert rot_angle(q, [0.0, 1.0, 0.0, 0.0]) < 1e-6


def test_fk_matches_maniskill_tcp_on_random_configurations(kin):
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mani_skill")
    import mani_skill.envs  # noqa: F401

    env = gym.make("PickCube-v1", obs_mode="state", control_mode="pd_ee_pose", sim_backend="physx_cpu",
                   render_backend="sapien_cpu", robot_uids="panda_wristcam").unwrapped
    env.reset(seed=0)
    qs = random_q(kin, 20, seed=1, margin=0.05)
    base = env.agent.robot.pose.p.numpy()[0]
    ms_p, ms_q = [], []
    for q in qs:
        env.agent.robot.set_qpos(torch.tensor([[*q, 0.04, 0.04]], dtype=torch.float32))
        pose = env.agent.tcp.pose
        ms_p.append(pose.p.numpy()[0] - base)
        ms_q.append(pose.q.numpy()[0])
    env.close()
    p, q = kin.fk(qs)
    assert np.abs(p - np.stack(ms_p)).max() < 1e-3  # about a millimetre (float32 simulator)
    assert rot_angle(q, np.stack(ms_q)).max() < 2e-3


def test_fk_batched_shapes_and_types(kin):
    qs = random_q(kin, 6, seed=2).reshape(2, 3, 7)
    p, q = kin.fk(qs)
    assert p.shape == (2, 3, 3) and q.shape == (2, 3, 4) and isinstance(p, np.ndarray)
    pt, _ = kin.fk(torch.as_tensor(qs))
    assert isinstance(pt, torch.Tensor)
    np.testing.assert_allclose(pt.numpy(), p)
    with pytest.raises(ValueError, match="qpos\\[..., :7\\]"):
        kin.fk(np.zeros(9))


def test_ik_round_trip_from_per_target_seeds(kin):
    rng = np.random.default_rng(3)
    q_true = random_q(kin, 16, seed=3)
    p, quat = kin.fk(q_true)
    seeds = np.clip(q_true + rng.normal(0, 0.1, q_true.shape), kin.lower.numpy(), kin.upper.numpy())
    q_sol, ok = kin.ik(p, quat, seeds)
    assert ok.all()
    p2, quat2 = kin.fk(q_sol)
    assert np.abs(p2 - p).max() < 1e-4
    assert rot_angle(quat2, quat).max() < 1e-3
    assert np.all(q_sol >= kin.lower.numpy() - 1e-9) and np.all(q_sol <= kin.upper.numpy() + 1e-9)
    # Euler targets give the same solutions as quaternion targets
    q_eul, ok2 = kin.ik(p, kin.fk_euler(q_true)[..., 3:], seeds)
    assert ok2.all() and np.abs(kin.fk(q_eul)[0] - p).max() < 1e-4


def test_ik_reports_unreachable_targets(kin):
    q, ok = kin.ik(np.array([[2.0, 0.0, 0.5]]), np.array([[np.pi, 0.0, 0.0]]), HOME, max_iters=50)
    assert not ok[0]


def test_euler_convention_and_wrap():
    rng = np.random.default_rng(4)
    e = np.stack([rng.uniform(0, 2 * np.pi, 50), rng.uniform(-1.4, 1.4, 50), rng.uniform(-3, 3, 50)], -1)
    back = matrix_to_euler_xyz(euler_xyz_to_matrix(torch.as_tensor(e))).numpy()
    np.testing.assert_allclose(back, e, atol=1e-9)
    # R = Rx(a) Ry(b) Rz(c): a pure rotation about z stays a rotation about the world z
    r = euler_xyz_to_matrix(torch.tensor([0.0, 0.0, 0.3], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(r[2], [0, 0, 1], atol=1e-12)


def test_task_definitions_use_the_same_euler_convention():
    from memory_manip.common import euler_xyz_to_matrix as np_e2m
    from memory_manip.common import quat_to_euler_xyz

    rng = np.random.default_rng(5)
    e = np.stack([rng.uniform(0, 2 * np.pi, 20), rng.uniform(-1.4, 1.4, 20), rng.uniform(-3, 3, 20)], -1)
    np.testing.assert_allclose(np_e2m(e), euler_xyz_to_matrix(torch.as_tensor(e)).numpy(), atol=1e-12)
    kin = PandaKinematics()
    qs = random_q(kin, 10, seed=6)
    np.testing.assert_allclose(quat_to_euler_xyz(kin.fk(qs)[1]), kin.fk_euler(qs)[:, 3:], atol=1e-7)


def test_joint_recording_to_ee_actions_drives_pd_ee_pose_to_the_same_place(kin):
    """Commanding FK(q) through ManiSkill's pd_ee_pose brings the TCP to where pd_joint_pos q would."""
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("mani_skill")
    import mani_skill.envs  # noqa: F401

    env = gym.make("PickCube-v1", obs_mode="state", control_mode="pd_ee_pose", sim_backend="physx_cpu",
                   render_backend="sapien_cpu", robot_uids="panda_wristcam").unwrapped
    env.reset(seed=0)
    start = env.agent.robot.get_qpos().numpy()[0, :7]
    target_q = np.stack([start + np.array([0.1, 0.05, -0.05, 0.05, 0.0, -0.05, 0.1]) * s for s in np.linspace(0, 1, 20)])
    actions = kin.ee_actions_from_joint_positions(target_q, np.ones(len(target_q)))
    assert actions.shape == (20, 7) and actions.dtype == np.float32
    for a in actions:
        env.step(a)
    for _ in range(10):
        env.step(actions[-1])
    tcp = env.agent.tcp.pose.p.numpy()[0] - env.agent.robot.pose.p.numpy()[0]
    env.close()
    np.testing.assert_allclose(tcp, actions[-1, :3], atol=3e-3)


def test_one_pass_jacobian_matches_pytorch_kinematics(kin):
    # the IK's Jacobian comes from one FK pass; it must be pytorch-kinematics' own
    q = torch.as_tensor(random_q(kin, 8, seed=3), dtype=kin.dtype)
    m, jac = kin._fk_and_jacobian(q)
    torch.testing.assert_close(jac, kin.chain.jacobian(q), atol=1e-6, rtol=0)
    torch.testing.assert_close(m, kin.chain.forward_kinematics(q).get_matrix())


def test_numpy_backend_matches_pytorch_kinematics(kin):
    """numpy inputs go through the numpy chain (fast at batch size 1), torch inputs through
    pytorch-kinematics: the same FK, Jacobian, rotation error and IK to rounding."""
    import pytorch_kinematics as pk

    from camp.kinematics import _np_matrix_to_axis_angle

    qs = random_q(kin, 32, seed=7, margin=0.02)
    m_np, m_t = kin.fk_matrix(qs), kin.fk_matrix(torch.as_tensor(qs)).numpy()
    np.testing.assert_allclose(m_np, m_t, rtol=0, atol=1e-12)
    p_np, q_np = kin.fk(qs)
    p_t, q_t = kin.fk(torch.as_tensor(qs))
    np.testing.assert_allclose(p_np, p_t.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(q_np, q_t.numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(kin.fk_euler(qs), kin.fk_euler(torch.as_tensor(qs)).numpy(), rtol=0, atol=1e-12)
    _, _, jac_np = kin._np.forward(qs, jacobian=True)
    _, jac_t = kin._fk_and_jacobian(torch.as_tensor(qs))
    np.testing.assert_allclose(jac_np, jac_t.numpy(), rtol=0, atol=1e-12)
    # rotation errors of every size, up to half turns (where pytorch-kinematics switches quaternion branch)
    rel = (m_np[:, None, :3, :3] @ m_np[None, :, :3, :3].transpose(0, 1, 3, 2)).reshape(-1, 3, 3)
    np.testing.assert_allclose(_np_matrix_to_axis_angle(rel), pk.matrix_to_axis_angle(torch.as_tensor(rel)).numpy(),
                               rtol=0, atol=1e-9)
    # IK: the same iterations from the same seeds, so the same solutions
    rng = np.random.default_rng(8)
    seeds = np.clip(qs + rng.normal(0, 0.1, qs.shape), kin.lower.numpy(), kin.upper.numpy())
    for rot in (q_np, kin.fk_euler(qs)[:, 3:]):
        q_a, ok_a = kin.ik(p_np, rot, seeds)
        q_b, ok_b = kin.ik(torch.as_tensor(p_np), torch.as_tensor(rot), torch.as_tensor(seeds))
        assert isinstance(q_a, np.ndarray) and isinstance(q_b, torch.Tensor)
        np.testing.assert_allclose(q_a, q_b.numpy(), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ok_a, ok_b.numpy())
