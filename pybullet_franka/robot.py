"""The Franka Panda in PyBullet: model, joint-space drives and the absolute TCP target controller.

The robot is ``pybullet_data``'s ``franka_panda/panda.urdf`` with two changes: its
``panda_grasptarget`` link (0.105 m in front of the hand) becomes ``panda_hand_tcp`` 0.1034 m in
front of it, which is where ManiSkill's Panda has its TCP (the ``pd_ee_pose`` end effector) and
what :class:`camp.kinematics.PandaKinematics` computes; and the fingers collide as boxes with
flat pads (:data:`FINGER_BOXES`) instead of the convex hulls of their meshes. The arm's joint
origins and axes are the same in both URDFs, so the same joint positions give the same TCP pose
in both simulators (``tests/test_pybullet_franka.py`` checks it to well under a millimetre).

Control mirrors ManiSkill's ``pd_ee_pose`` at the same frequencies: once per control step the
7-D action (TCP position and XYZ Euler angles in the robot base frame, gripper command) goes
through :meth:`camp.kinematics.PandaKinematics.ik`, seeded with the current joints, to joint
position targets; PyBullet's position motors then track them for the control step's physics
substeps. The gripper command maps ``[-1, 1]`` linearly to finger targets ``[-0.01, 0.04]`` m per
finger, as ManiSkill's Panda gripper controller does (a target below the closed limit keeps a
grasp squeezed). As in ManiSkill, whose Panda links have gravity disabled, the links' weight is
cancelled (joint torques from PyBullet's inverse dynamics, every substep), so the drives push
with their PD force alone (:meth:`PandaRobot.before_substep`).
"""

from __future__ import annotations

import functools
import hashlib
import re
import tempfile
from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data

from camp.kinematics import PandaKinematics
from memory_manip.common import GRIPPER_MAX_WIDTH, ROBOT_BASE_POS, gripper_state_from_width

#: ManiSkill's TCP offset in front of ``panda_hand`` (pybullet_data's grasp target is at 0.105)
TCP_OFFSET = 0.1034
TCP_LINK = "panda_hand_tcp"
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
#: arm motor force limits (N m): the Panda's joint torque limits
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: finger motor force (N): what ManiSkill's gripper drive (stiffness 1e3 N/m) squeezes with when its
#: target is 2-3 cm past the fingers, as in a grasp; PyBullet's stiff motor would otherwise
#: squeeze with the full limit (100 N) and push thin objects out between the finger pads
FINGER_FORCE = 25.0
#: position-motor gains of PyBullet's constraint-based drive (per physics substep)
ARM_POSITION_GAIN = 0.3
#: ManiSkill's arm drive stiffness (N m / rad). PyBullet's position motors are stiff constraints
#: up to their force limit; capping that limit every substep at this stiffness times the joint
#: error (the links' weight is cancelled separately, as ManiSkill disables the robot's gravity)
#: gives ManiSkill's compliance: a hand held back by an obstacle pushes with the force of a PD
#: drive, not with the joints' full torque. The experts' guarded moves (a peg on a hole's floor,
#: a finger on a button) rely on it.
ARM_STIFFNESS = 1e3
ARM_DAMPING = 1e2  # ManiSkill's arm drive damping (N m s / rad): the cap also brakes a moving joint
ARM_FORCE_MARGIN = 2.0
FINGER_POSITION_GAIN = 0.3
#: ManiSkill's gripper controller range, per finger (metres)
FINGER_LOWER, FINGER_UPPER = -0.01, 0.04
#: friction of the fingers' pads (the objects the tasks grasp carry friction of their own)
FINGER_FRICTION = 1.5


#: The fingers' collision boxes ``(centre, half size)`` in the left finger's frame (the right
#: finger's mirror them in y): a flat pad where the finger's inner face is (its last 18 mm, the
#: Panda's rubber pad) and a block for the rest, both inside the finger mesh's bounds. PyBullet
#: would take the convex hull of the finger mesh, and a peg held between two hulls touches them
#: along a line: pushed onto a hole's floor it turned about that line in the grasp, 7 degrees in
#: one probe, and then missed the next hole. Box against box gives a four-point face contact.
FINGER_BOXES = (((0.0, 0.007, 0.045), (0.0088, 0.007, 0.009)),
                ((0.0, 0.0145, 0.018), (0.0105, 0.0115, 0.018)))


def _finger_collision_xml(side: int) -> str:
    out = []
    for (x, y, z), (hx, hy, hz) in FINGER_BOXES:
        out.append(f'<collision><origin rpy="0 0 0" xyz="{x} {side * y} {z}"/>'
                   f'<geometry><box size="{2 * hx} {2 * hy} {2 * hz}"/></geometry></collision>')
    return "".join(out)


@functools.lru_cache(maxsize=1)
def panda_urdf_path() -> Path:
    """Path of the twin's Panda URDF: pybullet_data's, with its grasp target moved to ManiSkill's TCP
    and box collision shapes for the fingers (:data:`FINGER_BOXES`).

    Written once per machine into the temporary directory (named by a hash of its text), with
    absolute mesh paths, so nothing is written into the installed packages.
    """
    src = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
    text = src.read_text()
    text = re.sub(r'filename="(?:package://)?(meshes/[^"]+)"', lambda m: f'filename="{src.parent / m.group(1)}"', text)
    text, n = re.subn(r'(<joint name="panda_grasptarget_hand"[^>]*>.*?<origin rpy="0 0 0" xyz="0 0 )0\.105(")',
                      rf"\g<1>{TCP_OFFSET}\g<2>", text, flags=re.S)
    if n != 1:
        raise RuntimeError(f"{src} does not have the grasp-target joint this twin expects; pybullet==3.2.7 ships it")
    text = text.replace("panda_grasptarget", TCP_LINK)
    for link, side in (("panda_leftfinger", 1), ("panda_rightfinger", -1)):
        text, n = re.subn(rf'(<link name="{link}">.*?)<collision>.*?</collision>',
                          lambda m: m.group(1) + _finger_collision_xml(side), text, count=1, flags=re.S)
        if n != 1:
            raise RuntimeError(f"{src} has no collision shape for {link}; pybullet==3.2.7 ships one")
    out = Path(tempfile.gettempdir()) / f"camp_panda_tcp_{hashlib.sha1(text.encode()).hexdigest()[:12]}.urdf"
    if not out.exists():
        tmp = out.with_suffix(f".{np.random.randint(1 << 30)}.tmp")
        tmp.write_text(text)
        tmp.replace(out)  # atomic, so parallel workers never read half a file
    return out


@functools.lru_cache(maxsize=1)
def kinematics() -> PandaKinematics:
    """The Panda's kinematics (ManiSkill's chain, TCP ``panda_hand_tcp``), shared by all envs of a process."""
    return PandaKinematics()


class PandaRobot:
    """The Panda loaded into one PyBullet client, with ManiSkill's action semantics.

    Parameters
    ----------
    client : PyBullet physics client id.
    """

    def __init__(self, client: int):
        self.client = client
        self.kin = kinematics()
        self.uid = pb.loadURDF(str(panda_urdf_path()), basePosition=list(ROBOT_BASE_POS), useFixedBase=True,
                               flags=pb.URDF_ENABLE_CACHED_GRAPHICS_SHAPES, physicsClientId=client)
        names = {pb.getJointInfo(self.uid, j, physicsClientId=client)[1].decode(): j
                 for j in range(pb.getNumJoints(self.uid, physicsClientId=client))}
        links = {pb.getJointInfo(self.uid, j, physicsClientId=client)[12].decode(): j
                 for j in range(pb.getNumJoints(self.uid, physicsClientId=client))}
        self.arm = [names[n] for n in ARM_JOINTS]
        self.fingers = [names[n] for n in FINGER_JOINTS]
        self.joints = self.arm + self.fingers
        self.tcp_link = links[TCP_LINK]
        self.hand_link = links["panda_hand"]
        for j in self.fingers:  # a joint's index is its child link's: these are the finger links
            pb.changeDynamics(self.uid, j, lateralFriction=FINGER_FRICTION, physicsClientId=client)
        # ManiSkill's gripper is a mimic pair: the fingers move together, so a grasp centres the
        # object between them. Without the coupling one finger reaches the object first, pushes
        # it against the other's joint limit and holds it off-centre, and it slips out.
        gear = pb.createConstraint(self.uid, self.fingers[0], self.uid, self.fingers[1], pb.JOINT_GEAR, [1, 0, 0],
                                   [0, 0, 0], [0, 0, 0], physicsClientId=client)
        pb.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=FINGER_FORCE, physicsClientId=client)

    # ------------------------------------------------------------------ state
    def reset(self, qpos: np.ndarray) -> None:
        """Teleport to ``qpos`` (9,: arm and both fingers) at rest, with the drives holding it."""
        for j, q in zip(self.joints, np.asarray(qpos, dtype=np.float64)):
            pb.resetJointState(self.uid, j, float(q), 0.0, physicsClientId=self.client)
        self._drive(np.asarray(qpos[:7], dtype=np.float64), float(qpos[7]))

    def qpos_qvel(self) -> tuple[np.ndarray, np.ndarray]:
        """(9,) joint positions and (9,) joint velocities (arm, then fingers)."""
        st = pb.getJointStates(self.uid, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def set_qpos_qvel(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Restore joint positions and velocities (from :meth:`qpos_qvel`)."""
        for j, q, v in zip(self.joints, qpos, qvel):
            pb.resetJointState(self.uid, j, float(q), float(v), physicsClientId=self.client)

    def gripper_width(self) -> float:
        """Finger opening in metres (sum of both finger joints)."""
        return float(self.qpos_qvel()[0][7:].sum())

    def tcp_pose_base(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and quaternion ``(w, x, y, z)`` in the robot base frame, by FK of the joints."""
        p, q = self.kin.fk(self.qpos_qvel()[0][:7])
        return p, q

    def proprio(self) -> np.ndarray:
        """(7,) TCP position and XYZ Euler (base frame, by FK) and the gripper state (1 open, -1 closed)."""
        qpos = self.qpos_qvel()[0]
        pose = self.kin.fk_euler(qpos[:7])
        g = gripper_state_from_width(min(float(qpos[7:].sum()), GRIPPER_MAX_WIDTH))
        return np.concatenate([pose, [g]])

    def tcp_link_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """PyBullet's own world pose of the TCP link: position and quaternion ``(w, x, y, z)``."""
        st = pb.getLinkState(self.uid, self.tcp_link, computeForwardKinematics=True, physicsClientId=self.client)
        x, y, z, w = st[5]
        return np.array(st[4]), np.array([w, x, y, z])

    def hand_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation matrix of ``panda_hand`` (for the wrist camera)."""
        st = pb.getLinkState(self.uid, self.hand_link, computeForwardKinematics=True, physicsClientId=self.client)
        rot = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
        return np.array(st[4]), rot

    # ------------------------------------------------------------------ control
    def apply_action(self, action: np.ndarray) -> None:
        """Set the drive targets for one control step from a 7-D absolute TCP action (base frame)."""
        a = np.asarray(action, dtype=np.float64)
        q_now = self.qpos_qvel()[0][:7]
        q_target, _ = self.kin.ik(a[:3], a[3:6], q_now, max_iters=20, pos_tol=1e-4, rot_tol=1e-3)
        g = float(np.clip(a[6], -1.0, 1.0))
        self._drive(np.asarray(q_target, dtype=np.float64), FINGER_LOWER + (g + 1.0) / 2.0 * (FINGER_UPPER - FINGER_LOWER))

    def before_substep(self) -> None:
        """Cancel the links' weight and cap the arm motors' forces at a PD spring on the joint error.

        ManiSkill's Panda has its links' gravity disabled (its ``balance_passive_force``), so its
        PD drives push with the spring force alone. Here the links' gravity torques (PyBullet's
        inverse dynamics at rest) are applied as joint torques on top of the position motors,
        whose force is capped at :data:`ARM_STIFFNESS` times the joint error (see there). A cap
        that had to hold the arm's weight as well would let the arm push down with twice its
        weight (the motor stops holding and adds its cap): 60-100 N on a peg, which slipped up
        between the fingers when it met a hole's floor.
        """
        c = self.client
        st = pb.getJointStates(self.uid, self.joints, physicsClientId=c)
        q = [s[0] for s in st]
        v = np.abs([s[1] for s in st[:7]])
        grav = pb.calculateInverseDynamics(self.uid, q, [0.0] * 9, [0.0] * 9, physicsClientId=c)
        err = np.abs(self._q_target - np.asarray(q[:7]))
        forces = np.minimum(ARM_FORCES, ARM_STIFFNESS * err + ARM_DAMPING * v + ARM_FORCE_MARGIN)
        pb.setJointMotorControlArray(self.uid, self.arm, pb.POSITION_CONTROL, targetPositions=list(self._q_target),
                                     forces=list(forces), positionGains=[ARM_POSITION_GAIN] * 7, physicsClientId=c)
        # the links' weight, added to the motors' (the torque is applied for the next stepSimulation only)
        pb.setJointMotorControlArray(self.uid, self.joints, pb.TORQUE_CONTROL, forces=list(grav), physicsClientId=c)

    def _drive(self, q_arm: np.ndarray, finger: float) -> None:
        self._q_target = np.asarray(q_arm, dtype=np.float64).copy()
        pb.setJointMotorControlArray(self.uid, self.arm, pb.POSITION_CONTROL, targetPositions=list(q_arm),
                                     forces=list(ARM_FORCES), positionGains=[ARM_POSITION_GAIN] * 7,
                                     physicsClientId=self.client)
        pb.setJointMotorControlArray(self.uid, self.fingers, pb.POSITION_CONTROL, targetPositions=[finger, finger],
                                     forces=[FINGER_FORCE] * 2, positionGains=[FINGER_POSITION_GAIN] * 2,
                                     physicsClientId=self.client)
