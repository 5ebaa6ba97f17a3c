"""Franka Panda kinematics for absolute end-effector actions (pytorch-kinematics).

CAMP acts in a 7-D absolute end-effector space: TCP position and XYZ Euler angles in the robot
base frame, and the gripper command (``pd_ee_pose`` in ManiSkill). This module converts between
that space and joint space:

- :meth:`PandaKinematics.fk`: joint positions -> TCP pose (batched);
- :meth:`PandaKinematics.ik`: TCP pose -> joint positions from a seed configuration (batched,
  damped least squares on pytorch-kinematics' Jacobian, one seed per target);
- :meth:`PandaKinematics.ee_actions_from_joint_positions`: a joint-space recording (ManiSkill's
  ``pd_joint_pos`` motion-planning demos, teleoperation logs) -> the absolute end-effector actions
  CAMP trains on.

The default model is the Panda's published kinematic chain (joint origins, axes and limits, the
hand rotated by -45 degrees about the flange axis and the TCP 0.1034 m in front of the hand), the
same chain as ManiSkill's ``panda_v2``/``panda_v3`` URDFs whose ``panda_hand_tcp`` link is the
``pd_ee_pose`` end effector. Another URDF (e.g. PyBullet's ``franka_panda/panda.urdf``) can be
given with its end-effector link name.

Two backends compute the same chain: numpy inputs go through :class:`NumpySerialChain` (the
chain's transforms, read from pytorch-kinematics' parsed URDF, composed in numpy: ~0.1 ms per IK
iteration at batch size 1, ten times less than pytorch-kinematics' own forward pass, which
matters for a simulator that solves an IK in every control step), torch inputs through
pytorch-kinematics. Both agree to 1e-12 (``tests/test_kinematics.py``).

Euler angles follow ManiSkill's controller: ``"XYZ"`` in pytorch3d's convention,
``R = Rx(a) @ Ry(b) @ Rz(c)``; the first angle is returned in ``[0, 2 pi)`` so that a hand pointing
down (a = pi) does not flip between +pi and -pi.
"""

from __future__ import annotations

from pathlib import Path
from typing import Union

import numpy as np
import pytorch_kinematics as pk
import torch

ArrayLike = Union[np.ndarray, torch.Tensor]

# (name, parent origin xyz, origin rpy, lower, upper) of the seven revolute joints (axis z)
_PANDA_JOINTS = (
    ("panda_joint1", (0.0, 0.0, 0.333), (0.0, 0.0, 0.0), -2.8973, 2.8973),
    ("panda_joint2", (0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.0), -1.7628, 1.7628),
    ("panda_joint3", (0.0, -0.316, 0.0), (np.pi / 2, 0.0, 0.0), -2.8973, 2.8973),
    ("panda_joint4", (0.0825, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), -3.0718, -0.0698),
    ("panda_joint5", (-0.0825, 0.384, 0.0), (-np.pi / 2, 0.0, 0.0), -2.8973, 2.8973),
    ("panda_joint6", (0.0, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), -0.0175, 3.7525),
    ("panda_joint7", (0.088, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), -2.8973, 2.8973),
)
_FLANGE = 0.107  # panda_link7 -> panda_link8
_HAND_YAW = -np.pi / 4  # panda_link8 -> panda_hand
_TCP = 0.1034  # panda_hand -> panda_hand_tcp


def panda_urdf() -> str:
    """A kinematics-only URDF of the Panda arm up to ``panda_hand_tcp`` (no meshes, no fingers)."""
    links = ["panda_link0"] + [f"panda_link{i}" for i in range(1, 9)] + ["panda_hand", "panda_hand_tcp"]
    parts = ['<?xml version="1.0"?>', '<robot name="panda">']
    parts += [f'  <link name="{n}"/>' for n in links]
    for i, (name, xyz, rpy, lo, hi) in enumerate(_PANDA_JOINTS):
        parts.append(
            f'  <joint name="{name}" type="revolute"><parent link="panda_link{i}"/><child link="panda_link{i + 1}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="87" velocity="2.6"/></joint>'
        )
    parts.append(f'  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/>'
                 f'<origin xyz="0 0 {_FLANGE}" rpy="0 0 0"/></joint>')
    parts.append(f'  <joint name="panda_hand_joint" type="fixed"><parent link="panda_link8"/><child link="panda_hand"/>'
                 f'<origin xyz="0 0 0" rpy="0 0 {_HAND_YAW}"/></joint>')
    parts.append(f'  <joint name="panda_hand_tcp_joint" type="fixed"><parent link="panda_hand"/>'
                 f'<child link="panda_hand_tcp"/><origin xyz="0 0 {_TCP}" rpy="0 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def matrix_to_euler_xyz(rot: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> XYZ Euler angles (..., 3), first angle in ``[0, 2 pi)``."""
    e = pk.matrix_to_euler_angles(rot, "XYZ")
    return torch.cat([torch.remainder(e[..., :1], 2 * np.pi), e[..., 1:]], dim=-1)


def euler_xyz_to_matrix(euler: torch.Tensor) -> torch.Tensor:
    """XYZ Euler angles (..., 3) -> rotation matrices (..., 3, 3) (ManiSkill's ``pd_ee_pose`` convention)."""
    return pk.euler_angles_to_matrix(euler, "XYZ")


def _np_matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> quaternions ``(w, x, y, z)``: pytorch-kinematics' algorithm in numpy
    (the best-conditioned of the four candidates, no sign normalization)."""
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    q_abs = np.sqrt(np.maximum(np.stack([1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22,
                                         1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], axis=-1), 0.0))
    cand = np.stack([
        np.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], axis=-1),
        np.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], axis=-1),
        np.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], axis=-1),
        np.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], axis=-1),
    ], axis=-2) / (2.0 * np.maximum(q_abs, 0.1))[..., None]
    best = q_abs.argmax(axis=-1)
    return np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]


def _np_matrix_to_axis_angle(m: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle vectors (..., 3), as pytorch-kinematics computes them.

    pytorch-kinematics goes through the best-conditioned quaternion candidate. Where that is the
    one built from the trace (every rotation below ~120 degrees, so every IK error but a wild
    one), the vector is ``theta / (2 sin theta)`` times the skew part, computed here directly;
    elsewhere it takes the quaternion route, so the two agree everywhere (tested).
    """
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    diag = np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    if not np.all(tr >= 2.0 * diag.max(axis=-1) - tr):
        q = _np_matrix_to_quaternion(m)
        norms = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
        half = np.arctan2(norms, q[..., :1])
        angles = 2.0 * half
        small = np.abs(angles) < 1e-6
        ratio = np.where(small, 0.5 - angles * angles / 48.0, np.sin(half) / np.where(small, 1.0, angles))
        return q[..., 1:] / ratio
    v = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1)
    s2 = np.linalg.norm(v, axis=-1, keepdims=True)  # 2 sin(theta)
    theta = np.arctan2(s2, tr[..., None] - 1.0)
    small = theta < 1e-6
    return v * np.where(small, 0.5 + theta * theta / 12.0, theta / np.where(small, 1.0, s2))


def _np_matrix_to_euler_xyz(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> XYZ Euler angles, first angle in ``[0, 2 pi)`` (:func:`matrix_to_euler_xyz`)."""
    b = np.arcsin(np.clip(r[..., 0, 2], -1.0, 1.0))
    a = np.arctan2(-r[..., 1, 2], r[..., 2, 2])
    c = np.arctan2(-r[..., 0, 1], r[..., 0, 0])
    return np.stack([np.remainder(a, 2 * np.pi), b, c], axis=-1)


def _np_euler_xyz_to_matrix(e: np.ndarray) -> np.ndarray:
    """XYZ Euler angles (..., 3) -> rotation matrices, ``R = Rx(a) @ Ry(b) @ Rz(c)`` (:func:`euler_xyz_to_matrix`)."""
    ca, sa = np.cos(e[..., 0]), np.sin(e[..., 0])
    cb, sb = np.cos(e[..., 1]), np.sin(e[..., 1])
    cc, sc = np.cos(e[..., 2]), np.sin(e[..., 2])
    return np.stack([
        np.stack([cb * cc, -cb * sc, sb], axis=-1),
        np.stack([ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb], axis=-1),
        np.stack([sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb], axis=-1),
    ], axis=-2)


def _np_quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` (..., 4) -> rotation matrices (..., 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


class NumpySerialChain:
    """The forward kinematics and geometric Jacobian of a serial chain of revolute joints, in numpy.

    Built from a pytorch-kinematics ``SerialChain`` (its parsed link and joint offsets and joint
    axes), it composes the same transforms, in float64: the results agree with
    pytorch-kinematics to rounding (~1e-15, tested). It exists for speed at small batch sizes:
    every joint's transform is formed in one vectorized step and the chain is a run of 4x4
    products, ~30 numpy calls per pass against pytorch-kinematics' ~1 ms of batched tensor code.

    Parameters
    ----------
    chain : a serial chain whose movable joints are all revolute.
    ee_link : the end-effector frame of ``chain``.
    """

    def __init__(self, chain: pk.SerialChain, ee_link: str):
        fixed_before, axes, order = [], [], []
        fixed = np.eye(4)
        for f in chain.parents_indices[chain.frame_to_idx[ee_link]]:
            f = int(f)
            for off in (chain.link_offsets[f], chain.joint_offsets[f]):
                if off is not None:
                    fixed = fixed @ off.detach().cpu().double().numpy().reshape(4, 4)
            kind, j = int(chain.joint_type_indices[f]), int(chain.joint_indices[f])
            if kind == 1:  # revolute: the fixed transform since the previous joint, then the rotation
                a = chain.axes[j].detach().cpu().double().numpy()
                fixed_before.append(fixed)
                axes.append(a / np.linalg.norm(a))
                order.append(j)
                fixed = np.eye(4)
            elif kind != 0:
                raise ValueError(f"NumpySerialChain handles revolute joints only; frame "
                                 f"{chain.idx_to_frame[f]!r} has joint type {kind}")
        if order != list(range(len(order))):
            raise ValueError(f"the chain's joints are not in chain order: {order}")
        self.n_joints = len(order)
        self.fixed = np.stack(fixed_before)  # (n, 4, 4)
        self.tail = fixed  # last joint's frame -> end effector
        self.axes = np.stack(axes)  # (n, 3), each in its joint's frame
        # skew(axis) per joint, for Rodrigues' formula
        self._k = np.stack([np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]) for a in self.axes])
        self._k2 = self._k @ self._k

    def forward(self, q: np.ndarray, jacobian: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Joint positions (B, n) -> end-effector rotations (B, 3, 3), positions (B, 3) and,
        with ``jacobian``, geometric Jacobians (B, 6, n) (linear rows, then angular; base frame)."""
        b, n = q.shape[0], self.n_joints
        # every joint's rotation at once (Rodrigues: I + sin q K + (1 - cos q) K^2), then fixed @ rotation
        joint = np.zeros((b, n, 4, 4))
        joint[..., :3, :3] = np.eye(3) + np.sin(q)[..., None, None] * self._k + (1.0 - np.cos(q))[..., None, None] * self._k2
        joint[..., 3, 3] = 1.0
        local = self.fixed @ joint  # (B, n, 4, 4)
        frames = np.empty((b, n, 4, 4))
        t = local[:, 0]
        frames[:, 0] = t
        for i in range(1, n):
            t = t @ local[:, i]
            frames[:, i] = t
        ee = t @ self.tail
        rot, pos = ee[:, :3, :3], ee[:, :3, 3]
        if not jacobian:
            return rot, pos, None
        ax = (frames[..., :3, :3] @ self.axes[..., None])[..., 0]  # (B, n, 3): joint axes, base frame
        d = pos[:, None, :] - frames[..., :3, 3]
        # ax x d, written out (np.cross costs more than the rest of the Jacobian at these sizes)
        lin = ax[..., [1, 2, 0]] * d[..., [2, 0, 1]] - ax[..., [2, 0, 1]] * d[..., [1, 2, 0]]
        return rot, pos, np.concatenate([lin, ax], axis=-1).transpose(0, 2, 1)


class PandaKinematics:
    """Forward and inverse kinematics of the Panda arm's TCP in the robot base frame.

    Parameters
    ----------
    urdf : path to, or text of, a URDF; ``None`` uses :func:`panda_urdf`.
    ee_link : end-effector link of that URDF.
    dtype, device : torch dtype and device of the computations.

    Inputs may be numpy arrays or torch tensors with any leading batch shape; outputs have the
    input's type (numpy in, numpy out).
    """

    def __init__(self, urdf: str | Path | None = None, ee_link: str = "panda_hand_tcp",
                 dtype: torch.dtype = torch.float64, device: str = "cpu"):
        if urdf is None:
            text = panda_urdf()
        elif isinstance(urdf, Path) or (isinstance(urdf, str) and not urdf.lstrip().startswith("<")):
            text = Path(urdf).read_text()
        else:
            text = urdf
        self.dtype, self.device = dtype, torch.device(device)
        self.chain = pk.build_serial_chain_from_urdf(text.encode(), ee_link).to(dtype=dtype, device=self.device)
        self.joint_names = self.chain.get_joint_parameter_names()
        lim = self.chain.get_joint_limits()
        self.lower = torch.as_tensor(lim[0], dtype=dtype, device=self.device)
        self.upper = torch.as_tensor(lim[1], dtype=dtype, device=self.device)
        # the links moved by each revolute joint and its axis in that link's frame, for the
        # geometric Jacobian from one FK pass (chain.jacobian runs its own FK, and at batch size 1
        # it costs four times an FK: too slow for an IK inside every control step of a simulator)
        frames = [f for f in self.chain._serial_frames if f.joint.joint_type != "fixed"]
        self._jac_links = [f.name for f in frames] if all(f.joint.joint_type == "revolute" for f in frames) else None
        if self._jac_links is not None:
            self._jac_axes = torch.stack([f.joint.axis for f in frames]).to(dtype=dtype, device=self.device)
        self._ee_link = ee_link
        self._np = NumpySerialChain(self.chain, ee_link) if self._jac_links is not None and dtype == torch.float64 \
            else None
        self._np_lower = self.lower.cpu().numpy()
        self._np_upper = self.upper.cpu().numpy()

    @property
    def n_joints(self) -> int:
        """Number of actuated joints of the chain (7 for the Panda arm)."""
        return len(self.joint_names)

    # -------------------------------------------------------------------- helpers
    def _in(self, x: ArrayLike) -> tuple[torch.Tensor, bool]:
        is_np = not isinstance(x, torch.Tensor)
        return torch.as_tensor(np.asarray(x) if is_np else x, dtype=self.dtype, device=self.device), is_np

    @staticmethod
    def _out(x: torch.Tensor, is_np: bool) -> ArrayLike:
        return x.detach().cpu().numpy() if is_np else x

    def _check_q(self, q: torch.Tensor) -> None:
        if q.shape[-1] != self.n_joints:
            raise ValueError(f"joint positions must have {self.n_joints} entries in the last axis "
                             f"({', '.join(self.joint_names)}); got shape {tuple(q.shape)}. "
                             f"Drop the finger joints of a 9-D Panda qpos first: qpos[..., :7]")

    def _fk_matrix(self, q: torch.Tensor) -> torch.Tensor:
        shape = q.shape[:-1]
        m = self.chain.forward_kinematics(q.reshape(-1, self.n_joints)).get_matrix()
        return m.reshape(*shape, 4, 4)

    # -------------------------------------------------------------------- forward kinematics
    def _np_fk(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """TCP rotations (..., 3, 3) and positions (..., 3) by the numpy backend, or ``None`` where it does not apply."""
        if self._np is None or isinstance(qpos, torch.Tensor):
            return None
        q = np.asarray(qpos, dtype=np.float64)
        if q.shape[-1] != self.n_joints:
            self._check_q(torch.as_tensor(q))
        rot, pos, _ = self._np.forward(q.reshape(-1, self.n_joints))
        return rot.reshape(*q.shape[:-1], 3, 3), pos.reshape(*q.shape[:-1], 3)

    def fk_matrix(self, qpos: ArrayLike) -> ArrayLike:
        """Joint positions (..., 7) -> TCP homogeneous transforms (..., 4, 4) in the base frame."""
        fast = self._np_fk(qpos)
        if fast is not None:
            rot, pos = fast
            m = np.zeros(pos.shape[:-1] + (4, 4))
            m[..., :3, :3], m[..., :3, 3], m[..., 3, 3] = rot, pos, 1.0
            return m
        q, is_np = self._in(qpos)
        self._check_q(q)
        return self._out(self._fk_matrix(q), is_np)

    def fk(self, qpos: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
        """Joint positions (..., 7) -> TCP position (..., 3) and quaternion ``(w, x, y, z)`` (..., 4)."""
        fast = self._np_fk(qpos)
        if fast is not None:
            quat = _np_matrix_to_quaternion(fast[0])
            return fast[1], quat * np.where(quat[..., :1] < 0, -1.0, 1.0)
        q, is_np = self._in(qpos)
        self._check_q(q)
        m = self._fk_matrix(q)
        quat = pk.matrix_to_quaternion(m[..., :3, :3])
        quat = quat * torch.where(quat[..., :1] < 0, -1.0, 1.0)  # one hemisphere: w >= 0
        return self._out(m[..., :3, 3], is_np), self._out(quat, is_np)

    def fk_euler(self, qpos: ArrayLike) -> ArrayLike:
        """Joint positions (..., 7) -> TCP pose (..., 6): position and XYZ Euler angles."""
        fast = self._np_fk(qpos)
        if fast is not None:
            return np.concatenate([fast[1], _np_matrix_to_euler_xyz(fast[0])], axis=-1)
        q, is_np = self._in(qpos)
        self._check_q(q)
        m = self._fk_matrix(q)
        return self._out(torch.cat([m[..., :3, 3], matrix_to_euler_xyz(m[..., :3, :3])], dim=-1), is_np)

    def ee_actions_from_joint_positions(self, qpos: ArrayLike, gripper: ArrayLike) -> ArrayLike:
        """A joint-space recording -> absolute end-effector actions ``[x, y, z, rx, ry, rz, gripper]``.

        Parameters
        ----------
        qpos : (T, 7) arm joint targets (a ``pd_joint_pos`` action's first 7 entries) or positions.
        gripper : (T,) gripper command, passed through: ManiSkill's Panda gripper controller is the
            same in ``pd_joint_pos`` and ``pd_ee_pose`` (1 open, -1 closed).
        """
        pose = self.fk_euler(qpos)
        g = np.asarray(gripper) if isinstance(pose, np.ndarray) else torch.as_tensor(gripper, dtype=pose.dtype)
        if isinstance(pose, np.ndarray):
            return np.concatenate([pose, g.reshape(*pose.shape[:-1], 1)], axis=-1).astype(np.float32)
        return torch.cat([pose, g.reshape(*pose.shape[:-1], 1)], dim=-1)

    # -------------------------------------------------------------------- inverse kinematics
    def ik(self, pos: ArrayLike, rot: ArrayLike, q_seed: ArrayLike, max_iters: int = 100,
           damping: float = 1e-3, pos_tol: float = 1e-5, rot_tol: float = 1e-4,
           max_step: float = 0.2) -> tuple[ArrayLike, ArrayLike]:
        """TCP targets -> joint positions, by damped least squares from ``q_seed``.

        Parameters
        ----------
        pos : (..., 3) target TCP positions (base frame).
        rot : (..., 3) XYZ Euler angles, (..., 4) quaternions ``(w, x, y, z)`` or (..., 3, 3) matrices.
        q_seed : (..., 7) start configuration per target (e.g. the current joints), or (7,) for all.
        max_iters, damping, pos_tol, rot_tol : solver settings; iteration stops once every target
            is within ``pos_tol`` metres and ``rot_tol`` radians.
        max_step : largest joint change per iteration (radians), which keeps the solution on the
            seed's branch.

        Returns
        -------
        q : (..., 7) joint positions within the joint limits.
        converged : (...,) bool, whether each target was reached within the tolerances.
        """
        if self._np is not None and not any(isinstance(x, torch.Tensor) for x in (pos, rot, q_seed)):
            return self._ik_np(np.asarray(pos, dtype=np.float64), np.asarray(rot, dtype=np.float64),
                               np.asarray(q_seed, dtype=np.float64), max_iters, damping, pos_tol, rot_tol, max_step)
        p, is_np = self._in(pos)
        r, _ = self._in(rot)
        if r.shape[-1] == 3 and r.shape[-2:] != (3, 3):
            r = euler_xyz_to_matrix(r)
        elif r.shape[-1] == 4:
            r = pk.quaternion_to_matrix(r / r.norm(dim=-1, keepdim=True))
        shape = p.shape[:-1]
        p, r = p.reshape(-1, 3), r.reshape(-1, 3, 3)
        q, _ = self._in(q_seed)
        self._check_q(q)
        q = q.reshape(-1, self.n_joints).expand(p.shape[0], -1).clone()
        eye = torch.eye(6, dtype=self.dtype, device=self.device)
        measured = False  # whether err is the error at the final q
        for _ in range(max_iters):
            m, jac = self._fk_and_jacobian(q)  # jac: (B, 6, 7), linear rows then angular, base frame
            err = self._error_at(m, p, r)
            done = (err[:, :3].norm(dim=-1) < pos_tol) & (err[:, 3:].norm(dim=-1) < rot_tol)
            measured = bool(done.all())
            if measured:
                break
            jjt = jac @ jac.transpose(1, 2) + (damping ** 2) * eye
            dq = (jac.transpose(1, 2) @ torch.linalg.solve(jjt, err.unsqueeze(-1))).squeeze(-1)
            dq = dq * torch.clamp(max_step / dq.abs().amax(dim=-1, keepdim=True).clamp_min(1e-12), max=1.0)
            dq = torch.where(done.unsqueeze(-1), torch.zeros_like(dq), dq)
            q = torch.minimum(torch.maximum(q + dq, self.lower), self.upper)
        if not measured:  # the last iteration moved q: measure where it ended
            err = self._pose_error(q, p, r)
        conv = (err[:, :3].norm(dim=-1) < pos_tol * 10) & (err[:, 3:].norm(dim=-1) < rot_tol * 10)
        return self._out(q.reshape(*shape, self.n_joints), is_np), self._out(conv.reshape(shape), is_np)

    def _ik_np(self, p: np.ndarray, r: np.ndarray, q: np.ndarray, max_iters: int, damping: float, pos_tol: float,
               rot_tol: float, max_step: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`ik` on numpy inputs: the same iteration as the torch path, on :class:`NumpySerialChain`."""
        if r.shape[-1] == 3 and r.shape[-2:] != (3, 3):
            r = _np_euler_xyz_to_matrix(r)
        elif r.shape[-1] == 4:
            r = _np_quaternion_to_matrix(r / np.linalg.norm(r, axis=-1, keepdims=True))
        shape = p.shape[:-1]
        p, r = p.reshape(-1, 3), r.reshape(-1, 3, 3)
        if q.shape[-1] != self.n_joints:
            self._check_q(torch.as_tensor(q))
        q = np.broadcast_to(q.reshape(-1, self.n_joints), (p.shape[0], self.n_joints)).copy()
        damp = (damping ** 2) * np.eye(6)
        measured = False
        for _ in range(max_iters):
            m_rot, m_pos, jac = self._np.forward(q, jacobian=True)
            err = np.concatenate([p - m_pos, _np_matrix_to_axis_angle(r @ m_rot.transpose(0, 2, 1))], axis=-1)
            done = (np.linalg.norm(err[:, :3], axis=-1) < pos_tol) & (np.linalg.norm(err[:, 3:], axis=-1) < rot_tol)
            measured = bool(done.all())
            if measured:
                break
            jt = jac.transpose(0, 2, 1)
            dq = (jt @ np.linalg.solve(jac @ jt + damp, err[..., None]))[..., 0]
            dq = dq * np.minimum(max_step / np.maximum(np.abs(dq).max(axis=-1, keepdims=True), 1e-12), 1.0)
            dq[done] = 0.0
            q = np.minimum(np.maximum(q + dq, self._np_lower), self._np_upper)
        if not measured:
            m_rot, m_pos, _ = self._np.forward(q)
            err = np.concatenate([p - m_pos, _np_matrix_to_axis_angle(r @ m_rot.transpose(0, 2, 1))], axis=-1)
        conv = (np.linalg.norm(err[:, :3], axis=-1) < pos_tol * 10) & (np.linalg.norm(err[:, 3:], axis=-1) < rot_tol * 10)
        return q.reshape(*shape, self.n_joints), conv.reshape(shape)

    def _fk_and_jacobian(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """End-effector transforms (B, 4, 4) and geometric Jacobians (B, 6, n) from one FK pass."""
        if self._jac_links is None:  # a chain with prismatic joints: pytorch-kinematics' own Jacobian
            return self.chain.forward_kinematics(q).get_matrix(), self.chain.jacobian(q)
        fr = self.chain.forward_kinematics(q, end_only=False)
        ms = torch.stack([fr[n].get_matrix() for n in self._jac_links], dim=1)  # (B, n, 4, 4)
        m = fr[self._ee_link].get_matrix()
        axis = (ms[..., :3, :3] @ self._jac_axes.unsqueeze(-1)).squeeze(-1)  # joint axes, base frame
        lin = torch.cross(axis, m[:, None, :3, 3] - ms[..., :3, 3], dim=-1)
        return m, torch.cat([lin, axis], dim=-1).transpose(1, 2)

    def _pose_error(self, q: torch.Tensor, p: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        return self._error_at(self.chain.forward_kinematics(q).get_matrix(), p, r)

    @staticmethod
    def _error_at(m: torch.Tensor, p: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        dp = p - m[:, :3, 3]
        # rotation error as the axis-angle vector of R_target R_current^T (base frame)
        dr = pk.matrix_to_axis_angle(r @ m[:, :3, :3].transpose(1, 2))
        return torch.cat([dp, dr], dim=-1)
