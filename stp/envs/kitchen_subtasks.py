"""Scripted controllers for FrankaKitchen's seven subtasks, on the Cartesian controller.

Six subtasks turn or slide one joint of the scene (two knobs, the light switch, the slide
cabinet, the hinge cabinet's right door, the microwave door). One script serves them all:
reach an approach point in front of the object's site, move in to the contact point,
close the fingers when the subtask grasps, then drive the joint to its goal by following
the hand's grip point in the moving body's frame, a bounded angle (or distance) ahead
of the joint's measured value, so the hand never runs away from an object that lags;
then let go and back off. The kettle is carried: grasp its handle, lift, carry towards
the top-left burner, set it down, let go.

Every waypoint comes from the model: sites (`knob2_site`, `microhandle_site`, ...),
joint anchors and axes (`data.xanchor`, `data.xaxis`), body frames. Each script judges its
own success by FrankaKitchen's rule (its qpos elements within 0.3 of the goal) and fails
when it loses its grip, misses its approach point or runs past its step bound; the
collection then retries it from wherever the hand is, up to `MAX_ATTEMPTS` times. Per
attempt, `SubtaskVariation` draws speeds, approach and grasp offsets, so no two
episodes move alike.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from stp.envs.kitchen import BONUS_THRESH, OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES
from stp.envs.kitchen_controller import FINGER_JOINTS, CartesianController, rotation_about

SUBTASKS = (
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "microwave",
    "kettle",
)
MAX_ATTEMPTS = 2  # tries per subtask; a subtask still undone after them is given up
# Steps one attempt may take, transit from anywhere in the kitchen included; an attempt
# past its bound has failed. Measured from reset without noise: 70, 72, 36, 61, 122, 88,
# 44 steps; the bounds leave room for noise, longer transits and a knob's wrist half turn.
STEP_BOUNDS = {
    "bottom burner": 120,
    "top burner": 120,
    "light switch": 70,
    "slide cabinet": 90,
    "hinge cabinet": 160,
    "microwave": 140,
    "kettle": 90,
}
OPEN, CLOSED = 1.0, -1.0  # finger actions
FINGER_REACH = 0.03  # m from the end-effector site to the middle of the finger pads
BACK_OFF = np.array([0.0, -0.08, 0.02])  # m the open hand withdraws after a subtask
# set down under the knobs and the light switch, the kettle is left further: a hand that
# rose from 8 cm off it hit knob 2 or the switch on its way (measured: the light switch
# failed 3 of 6 times after the microwave and the kettle)
KETTLE_BACK_OFF = np.array([0.0, -0.15, 0.02])
TRANSIT_STEPS = 60  # steps to the approach point (from anywhere in the kitchen)
WRIST_MARGIN = 0.2  # rad of joint 7's range a twist keeps free
SLIP_DISTANCE = 0.04  # m between the hand and its grip point that means it let go
# A drive whose joint moved less than this share of its lead over STALL_STEPS steps is
# stuck (the arm at its reach, the grip slipping): it stops rather than wait out its
# bound, measured on the microwave, whose door stalls near -0.5 rad.
STALL_STEPS = 10
STALL_MOTION = 0.1
SHUT_FINGERS = 0.01  # m of finger opening, both fingers, below which nothing is held
SUCCESS_MARGIN = 0.7  # a script drives its object to 70% of FrankaKitchen's threshold

# A script is a generator of actions that returns whether its subtask is done.
Script = Generator[np.ndarray, None, bool]


@dataclass(frozen=True)
class JointSubtask:
    """How to do a subtask that turns or slides one joint (see the module docstring)."""

    task: str  # FrankaKitchen's name for it
    joint: str  # the joint the hand drives
    site: str  # the handle the hand engages
    contact: tuple[float, float, float]  # end-effector offset from the site at contact (m)
    goal: float  # joint value driven to (past FrankaKitchen's threshold)
    lead: float  # how far (rad or m) the hand's target runs ahead of the joint
    drive_steps: int  # steps the drive may take in one attempt
    approach: tuple[float, float, float] = (0.0, -0.08, 0.0)  # approach point - contact
    grasp: bool = True  # close the fingers on the handle (else push with closed fingers)
    twist: bool = False  # turn the hand with the joint (knobs, the microwave door)


# Offsets are in the world frame; the hand points along +y (into the kitchen) with its
# fingers opening along x, as at reset, and FINGER_REACH puts a vertical handle between
# the pads. The knobs are gripped across and turned with the wrist (slowly: a grip turns
# a knob by friction); the light switch is pushed sideways with closed fingers. The
# microwave door opens towards the robot, so its handle is pulled along the fingers and
# can slip out (measured near -0.45 rad, FrankaKitchen's threshold): the hand grips it
# deep, turns with the door (measured: held square, the door stalled near -0.35 rad),
# and a retry grips it again where it was left. The hinge door's vertical bar looks the
# same to the hand at any door angle, and the hand keeps its orientation on it.
KNOB_CONTACT = (0.0, -0.045, 0.0)
BAR_CONTACT = (0.0, -FINGER_REACH, 0.0)
DEEP_BAR_CONTACT = (0.0, -0.012, 0.0)  # a door's bar near the fingers' roots
JOINT_SUBTASKS = {
    s.task: s
    for s in (
        JointSubtask("bottom burner", "knob_Joint_2", "knob2_site", KNOB_CONTACT, goal=-1.0,
                     lead=0.5, drive_steps=70, twist=True),
        JointSubtask("top burner", "knob_Joint_4", "knob4_site", KNOB_CONTACT, goal=-1.0,
                     lead=0.5, drive_steps=70, twist=True),
        JointSubtask("light switch", "light_switch", "light_site", (0.05, -0.03, 0.0),
                     goal=-0.7, lead=0.4, drive_steps=60, approach=(0.03, -0.08, 0.0),
                     grasp=False),
        JointSubtask("slide cabinet", "slide_cabinet", "slide_site", BAR_CONTACT, goal=0.3,
                     lead=0.06, drive_steps=60),
        JointSubtask("hinge cabinet", "right_hinge_cabinet", "hinge_site2", DEEP_BAR_CONTACT,
                     goal=1.5, lead=0.05, drive_steps=110),
        JointSubtask("microwave", "microwave", "microhandle_site", DEEP_BAR_CONTACT,
                     goal=-0.8, lead=0.05, drive_steps=80, twist=True),
    )
}  # fmt: skip
KETTLE_LIFT = 0.06  # m above its resting height while carried
# where its body is set down: within FrankaKitchen's threshold of the goal (-0.23, 0.75),
# short of the knobs, which the hand would hit further on
KETTLE_PLACE_XY = np.array([-0.24, 0.64])


@dataclass(frozen=True)
class SubtaskVariation:
    """What changes between attempts: how fast, and where the hand goes in."""

    max_step: float  # m per step of the hand's fastest moves
    approach_jitter: np.ndarray  # (3,) m added to the approach point
    grasp_jitter: np.ndarray  # (3,) m added to the contact point

    @classmethod
    def sample(cls, rng: np.random.Generator) -> SubtaskVariation:
        return cls(
            max_step=float(rng.uniform(0.045, 0.07)),
            approach_jitter=rng.uniform(-0.02, 0.02, 3),
            grasp_jitter=rng.uniform(-0.005, 0.005, 3) * np.array([1.0, 0.5, 1.0]),
        )

    @classmethod
    def none(cls) -> SubtaskVariation:
        return cls(0.06, np.zeros(3), np.zeros(3))


def bounded(script: Script, bound: int) -> Script:
    """`script`, stopped as a failure after `bound` actions."""
    for _ in range(bound):
        try:
            action = next(script)
        except StopIteration as finished:
            return bool(finished.value)
        yield action
    script.close()
    return False


def task_distance(qpos: np.ndarray, task: str) -> float:
    """How far `task`'s qpos elements are from FrankaKitchen's goal for it."""
    return float(np.linalg.norm(qpos[OBS_ELEMENT_INDICES[task]] - OBS_ELEMENT_GOALS[task]))


def completed_subtasks(qpos: np.ndarray) -> list[str]:
    """The subtasks FrankaKitchen counts as done in the scene state `qpos`."""
    return [task for task in SUBTASKS if task_distance(qpos, task) < BONUS_THRESH]


class SubtaskScripts:
    """Writes the scripts of one scene: `script(task, variation)` is a generator of actions
    for the environment, returning whether the subtask got done."""

    def __init__(self, model: Any, data: Any, controller: CartesianController):
        self.model, self.data, self.controller = model, data, controller
        # the hand's orientation at reset: pointing into the kitchen
        self.home_rotation = controller.pose()[1]
        self._fingers = [self._joint(name)[1] for name in FINGER_JOINTS]

    def script(self, task: str, variation: SubtaskVariation) -> Script:
        """One attempt at `task`, given up after its `STEP_BOUNDS` steps."""
        if task == "kettle":
            script = self._kettle(variation)
        elif task in JOINT_SUBTASKS:
            script = self._joint_subtask(JOINT_SUBTASKS[task], variation)
        else:
            raise ValueError(f"unknown kitchen subtask {task!r}; known: {', '.join(SUBTASKS)}")
        return bounded(script, STEP_BOUNDS[task])

    # -- primitives ------------------------------------------------------------------
    def succeeded(self, task: str) -> bool:
        """FrankaKitchen's verdict: `task`'s elements within its threshold of the goal."""
        return task_distance(self.data.qpos, task) < BONUS_THRESH

    def done(self, task: str) -> bool:
        """Far enough past the threshold to stop driving (noise cannot undo it)."""
        return task_distance(self.data.qpos, task) < SUCCESS_MARGIN * BONUS_THRESH

    def fingers_shut(self) -> bool:
        """Whether the fingers closed on nothing (a grip that let go)."""
        return float(self.data.qpos[self._fingers].sum()) < SHUT_FINGERS

    def move(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        gripper: float,
        max_step: float,
        tolerance: float,
        max_steps: int,
    ) -> Generator[np.ndarray, None, bool]:
        """Head for a pose until within `tolerance` m (True) or `max_steps` ran out."""
        for _ in range(max_steps):
            here, _ = self.controller.pose()
            if np.linalg.norm(here - position) < tolerance:
                return True
            yield self.controller.action(position, rotation, gripper, max_step=max_step)
        return False

    def hold(
        self, position: np.ndarray, rotation: np.ndarray, gripper: float, steps: int
    ) -> Generator[np.ndarray, None, None]:
        for _ in range(steps):
            yield self.controller.action(position, rotation, gripper)

    def _joint(self, name: str) -> tuple[int, int]:
        joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        return joint, int(self.model.jnt_qposadr[joint])

    def _site(self, name: str) -> np.ndarray:
        site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        return self.data.site_xpos[site].copy()

    # -- the six joint subtasks --------------------------------------------------------
    def _joint_subtask(self, spec: JointSubtask, variation: SubtaskVariation) -> Script:
        joint, address = self._joint(spec.joint)
        body = int(self.model.jnt_bodyid[joint])
        hinge = int(self.model.jnt_type[joint]) == int(mujoco.mjtJoint.mjJNT_HINGE)
        contact = self._site(spec.site) + np.array(spec.contact) + variation.grasp_jitter
        approach = contact + np.array(spec.approach) + variation.approach_jitter
        fast = variation.max_step
        roll = self._grip_roll(spec, joint, address) if spec.twist else 0.0
        axis = self.home_rotation[:, 2]
        rotation = rotation_about(axis, roll) @ self.home_rotation
        # the approach point, then in to the contact point at half speed; a half turn is
        # made in two quarters (one target a half turn away has no direction), the first
        # on the way, short of the approach point
        fingers = OPEN if spec.grasp else CLOSED
        if roll:
            halfway = rotation_about(axis, 0.5 * roll) @ self.home_rotation
            short = approach + np.array([0.0, -0.08, 0.0])
            yield from self.move(short, halfway, fingers, fast, 0.05, TRANSIT_STEPS)
        if not (yield from self.move(approach, rotation, fingers, fast, 0.02, TRANSIT_STEPS)):
            return self.succeeded(spec.task)  # (a retry starts where the hand got to)
        if not (yield from self.move(contact, rotation, fingers, 0.5 * fast, 0.012, 25)):
            return self.succeeded(spec.task)
        gripper = CLOSED
        if spec.grasp:
            yield from self.hold(contact, rotation, CLOSED, 6)
        # the grip point and the hand's orientation in the object body's frame
        frame_position = self.data.xpos[body].copy()
        frame_rotation = self.data.xmat[body].reshape(3, 3).copy()
        hand_position, hand_rotation = self.controller.pose()
        local_position = frame_rotation.T @ (hand_position - frame_position)
        local_rotation = frame_rotation.T @ hand_rotation
        progress = [float(self.data.qpos[address])]  # the joint's value, step by step
        for _ in range(spec.drive_steps):
            value = float(self.data.qpos[address])
            progress.append(value)
            stalled = len(progress) > STALL_STEPS and abs(
                value - progress[-STALL_STEPS]
            ) < STALL_MOTION * abs(spec.lead)
            if self.done(spec.task) or stalled:
                break  # done, or stuck (a retry grips again)
            ahead = float(np.clip(spec.goal - value, -spec.lead, spec.lead))
            frame_position = self.data.xpos[body]
            frame_rotation = self.data.xmat[body].reshape(3, 3)
            grip = frame_position + frame_rotation @ local_position
            lost = np.linalg.norm(self.controller.pose()[0] - grip) > SLIP_DISTANCE
            if lost or (spec.grasp and self.fingers_shut()):
                break  # the hand lost the handle: this attempt failed
            turned = frame_rotation @ local_rotation if spec.twist else rotation
            if hinge:
                anchor, axis = self.data.xanchor[joint], self.data.xaxis[joint]
                turn = rotation_about(axis, ahead)
                target = anchor + turn @ (grip - anchor)
                target_rotation = turn @ turned if spec.twist else rotation
            else:
                target = grip + self.data.xaxis[joint] * ahead
                target_rotation = turned
            yield self.controller.action(target, target_rotation, gripper, max_step=fast)
        # let go and back off towards the robot, then judge (a door can swing back)
        here, now = self.controller.pose()
        yield from self.hold(here, now, OPEN, 4 if spec.grasp else 0)
        yield from self.move(here + BACK_OFF, now, OPEN, fast, 0.02, 12)
        return self.succeeded(spec.task)

    def _grip_roll(self, spec: JointSubtask, joint: int, address: int) -> float:
        """0, or a half turn of the hand about its axis (a two-finger grip is the same
        turned over) where turning the wrist with the joint would take joint 7 past its
        range: after the kettle it sits near its upper limit, and a knob gripped from
        there could not be turned (measured: the top burner failed 6 of 6 times)."""
        arm = self.controller.arm
        wrist = float(self.data.qpos[arm.qpos[-1]])
        hand_axis = self.controller.pose()[1][:, 2]
        turn = float(self.data.xaxis[joint] @ hand_axis) * (spec.goal - self.data.qpos[address])
        low, high = arm.low[-1] + WRIST_MARGIN, arm.high[-1] - WRIST_MARGIN
        if wrist + turn > high:
            return -np.pi
        if wrist + turn < low:
            return np.pi
        return 0.0

    # -- the kettle ----------------------------------------------------------------------
    def _kettle(self, variation: SubtaskVariation) -> Script:
        fast = variation.max_step
        # fingers closing vertically on the handle, a bar along x on the kettle's top
        rotation = rotation_about(self.home_rotation[:, 2], -np.pi / 2) @ self.home_rotation
        handle = self._site("kettle_site")
        contact = handle + np.array([0.0, -0.005, 0.0]) + variation.grasp_jitter
        approach = contact + np.array([0.0, -0.1, 0.02]) + variation.approach_jitter
        if not (yield from self.move(approach, rotation, OPEN, fast, 0.02, TRANSIT_STEPS)):
            return self.succeeded("kettle")
        if not (yield from self.move(contact, rotation, OPEN, 0.5 * fast, 0.012, 25)):
            return self.succeeded("kettle")
        yield from self.hold(contact, rotation, CLOSED, 4)
        lifted = contact + np.array([0.0, 0.0, KETTLE_LIFT])
        yield from self.move(lifted, rotation, CLOSED, 0.6 * fast, 0.015, 15)
        carried = lifted.copy()
        kettle = self._joint("kettle")[1]  # its free joint: x, y, z, then a quaternion
        carried[:2] += KETTLE_PLACE_XY - self.data.qpos[kettle : kettle + 2]
        yield from self.move(carried, rotation, CLOSED, 0.6 * fast, 0.015, 30)
        placed = carried - np.array([0.0, 0.0, KETTLE_LIFT - 0.005])
        yield from self.move(placed, rotation, CLOSED, 0.5 * fast, 0.01, 15)
        here, now = self.controller.pose()
        yield from self.hold(here, now, OPEN, 3)
        yield from self.move(here + KETTLE_BACK_OFF, now, OPEN, fast, 0.02, 12)
        return self.succeeded("kettle")
