"""Cartesian control of FrankaKitchen's arm through MuJoCo's own kinematics.

FrankaKitchen's action is a joint velocity in [-1, 1] x 2 rad/s; the environment turns it
into a position-servo target `ctrl = observed qpos + 2 a dt` (dt = 40 x 2 ms). The servos
(kp 870 / 120, joint damping 100 / 10) neither hold the arm against gravity nor follow a
commanded step in one step, so a plain "velocity = Jacobian pseudo-inverse x error" arm
sags and lags. This controller

- reads the `end_effector` site's pose (`data.site_xpos`, `data.site_xmat`) and its
  Jacobian (`mujoco.mj_jacSite`, the seven arm columns), and solves a 6-D damped least
  squares for the joint step that moves the site towards a target pose;
- adds the step's velocity feed-forward (the servo must run ahead of the joint by the
  damping force plus half a step) and the gravity feed-forward `qfrc_bias / kp`, the
  offset a position servo needs to hold still;
- locks joints that would leave their range (joint 2 starts at its limit) and pulls the
  others, in the Jacobian's null space, towards the posture the arm had when the
  controller was made (FrankaKitchen's reset): a 7-joint arm reaches a pose in many
  postures, and one that wandered off (joint 7 turned half a turn, say) can no longer
  reach the next handle; measured: the microwave failed 8 of 8 times after the slide
  cabinet with a pull towards mid-range.

The arm's joint names, limits and gains are read from the model, not written down here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
END_EFFECTOR_SITE = "end_effector"
ACTION_SCALE = 2.0  # FrankaKitchen: action 1 = 2 rad/s (franka_env.py's act_rng)
DAMPING = 0.05  # lambda of the damped least squares (m and rad)
LIMIT_MARGIN = 0.05  # rad kept free at each end of a joint's range
NULL_SPACE_GAIN = 0.05  # share of the distance to the rest posture closed per step


@dataclass(frozen=True)
class ArmModel:
    """The arm's indices and gains in a MuJoCo model (all read from the model)."""

    site: int  # end-effector site id
    qpos: np.ndarray  # (7,) qpos addresses of the arm joints
    dofs: np.ndarray  # (7,) dof addresses
    low: np.ndarray  # (7,) joint range, rad
    high: np.ndarray
    kp: np.ndarray  # (7,) servo gains of the arm's actuators
    damping: np.ndarray  # (7,) joint damping
    dt: float  # seconds per environment step


def arm_model(model: Any, frame_skip: int) -> ArmModel:
    """Look the arm up in `model` (FrankaKitchen's), stepped `frame_skip` substeps at a time."""
    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in ARM_JOINTS]
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, END_EFFECTOR_SITE)
    if min(joints) < 0 or site < 0:
        raise ValueError("the model has no Franka arm (panda0 joints, end_effector site)")
    actuators = [int(np.flatnonzero(model.actuator_trnid[:, 0] == j)[0]) for j in joints]
    dofs = model.jnt_dofadr[joints]
    return ArmModel(
        site=site,
        qpos=model.jnt_qposadr[joints].copy(),
        dofs=dofs.copy(),
        low=model.jnt_range[joints, 0].copy(),
        high=model.jnt_range[joints, 1].copy(),
        kp=model.actuator_gainprm[actuators, 0].copy(),
        damping=model.dof_damping[dofs].copy(),
        dt=float(model.opt.timestep * frame_skip),
    )


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) turning `current` (3, 3) into `target` (3, 3), world frame."""
    delta = target @ current.T
    skew = 0.5 * np.array(
        [delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0], delta[1, 0] - delta[0, 1]]
    )
    sin = np.linalg.norm(skew)
    cos = np.clip((np.trace(delta) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arctan2(sin, cos)
    if sin < 1e-9:
        return skew  # identity (or a half turn, which the scripts never ask for)
    return skew * (angle / sin)


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation matrix (3, 3) of `angle` rad about the unit vector `axis`."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(angle))
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, quat)
    return matrix.reshape(3, 3)


class CartesianController:
    """Moves the end-effector site towards target poses, one environment step at a time."""

    def __init__(self, model: Any, data: Any, frame_skip: int, *, gravity: bool = True):
        self.model, self.data = model, data
        self.arm = arm_model(model, frame_skip)
        self.gravity = gravity  # False drops the gravity feed-forward (the tests' contrast)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        # A servo follows a joint moving dq per step when it leads by dq (1/2 + b / (kp dt))
        # (half a step of travel plus the damping force), see the module docstring.
        self._lead = 0.5 + self.arm.damping / (self.arm.kp * self.arm.dt)
        # the posture the null space pulls towards, inside the joints' margins
        self.rest = np.clip(
            data.qpos[self.arm.qpos], self.arm.low + LIMIT_MARGIN, self.arm.high - LIMIT_MARGIN
        )

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The end-effector site's position (3,) and orientation (3, 3), copies."""
        site = self.arm.site
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    def joint_step(self, twist: np.ndarray) -> np.ndarray:
        """The arm's joint step (7,) that moves the site by `twist` (6,: metres, rad).

        Damped least squares on the site's Jacobian; a joint that would pass its range
        (less a margin) is locked and the rest solved again; the null space pulls the
        free joints towards the rest posture.
        """
        arm = self.arm
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, arm.site)
        jacobian = np.vstack([self._jacp[:, arm.dofs], self._jacr[:, arm.dofs]])  # (6, 7)
        q = self.data.qpos[arm.qpos]
        free = np.ones(7, dtype=bool)
        step = np.zeros(7)
        for _ in range(7):
            jac = jacobian[:, free]
            inverse = jac.T @ np.linalg.inv(jac @ jac.T + DAMPING**2 * np.eye(6))  # (k, 6)
            step = np.zeros(7)
            step[free] = inverse @ twist
            null = (np.eye(int(free.sum())) - inverse @ jac) @ (self.rest - q)[free]
            step[free] += NULL_SPACE_GAIN * null
            leaving = free & (
                ((q + step < arm.low + LIMIT_MARGIN) & (step < 0))
                | ((q + step > arm.high - LIMIT_MARGIN) & (step > 0))
            )
            if not leaving.any():
                break
            free &= ~leaving
        return step

    def action(
        self,
        target_position: np.ndarray,
        target_rotation: np.ndarray,
        gripper: float,
        max_step: float = 0.05,
        gain: float = 0.7,
        max_turn: float = 0.25,
    ) -> np.ndarray:
        """The action (9,) that moves the site towards the target pose this step.

        `gain` of the pose error is asked for per step, at most `max_step` metres and
        `max_turn` rad; `gripper` is the fingers' action (1 opens, -1 closes).
        """
        position, rotation = self.pose()
        move = gain * (np.asarray(target_position) - position)
        distance = np.linalg.norm(move)
        if distance > max_step:
            move *= max_step / distance
        turn = gain * rotation_error(np.asarray(target_rotation), rotation)
        angle = np.linalg.norm(turn)
        if angle > max_turn:
            turn *= max_turn / angle
        step = self.joint_step(np.concatenate([move, turn]))
        offset = self._lead * step
        if self.gravity:
            offset = offset + self.data.qfrc_bias[self.arm.dofs] / self.arm.kp
        action = np.empty(9)
        action[:7] = offset / (ACTION_SCALE * self.arm.dt)
        action[7:] = gripper
        return np.clip(action, -1.0, 1.0)
