"""The scripted cube transfer, run closed loop in gym-aloha's joint-control scene.

Each step the script reads where the arms and the cube are and sends 14 joint targets:
- the right fingertips go above the cube, down, close on it, and lift it to a meeting point
  jittered per episode; the left fingertips wait beside that point, come in on the cube where it
  actually hangs, close, hold while the right opens, and both arms retreat;
- the fingertip targets of a timeline of waypoints (and each gripper's orientation: the right
  pitched down, the left turned a quarter about the forward axis so its fingers close on the
  faces the right leaves free) become joint targets by damped least-squares inverse kinematics
  on a scratch copy of the arm's kinematics, started from the joints the arm is at.
So a target the arm did not reach, or a perturbation added to the sent targets, is corrected on
the next step from the state: the script recovers, which a replayed joint plan does not.
"""

import mujoco
import numpy as np

from lerobot_orbit.envs.aloha import sim

# The arm joints (qpos / dof indices) of each side; each arm's gripper comes after its 6 joints.
ARM_JOINTS = {"left": slice(0, 6), "right": slice(8, 14)}
CUBE_REST = 0.03  # m: the cube's centre rests this far below its spawn height
MEET = np.array([0.0, 0.5, 0.25])  # the hand-over point, jittered per episode
MEET_JITTER = (np.array([-0.05, -0.05, -0.03]), np.array([0.05, 0.05, 0.05]))
RIGHT_HOLD = np.array([0.03, 0.0, 0.0])  # the right fingertips at the meeting point + this
LEFT_PARK = np.array([-0.15, 0.0, 0.0])  # where the left fingertips wait, from the meeting point
LEFT_GRASP = np.array([-0.02, 0.0, 0.0])  # the left fingertips close here, from the cube's centre
LEFT_ROLL = 90.0  # degrees about x of the left gripper


def quat(roll: float, pitch: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a turn by `roll` degrees about x, then `pitch` about y."""
    qx = np.array([np.cos(np.deg2rad(roll) / 2), np.sin(np.deg2rad(roll) / 2), 0.0, 0.0])
    qy = np.array([np.cos(np.deg2rad(pitch) / 2), 0.0, np.sin(np.deg2rad(pitch) / 2), 0.0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qy, qx)
    return out


def rotation(q: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3)


def interpolate(waypoints: list[tuple[float, np.ndarray, float]], t: float) -> tuple[np.ndarray, float]:
    """Linear interpolation of (time, position, gripper) waypoints at time t (held at the ends)."""
    for (t0, p0, g0), (t1, p1, g1) in zip(waypoints, waypoints[1:], strict=False):
        if t0 <= t <= t1:
            f = (t - t0) / max(t1 - t0, 1e-9)
            return p0 + (p1 - p0) * f, g0 + (g1 - g0) * f
    return waypoints[-1][1], waypoints[-1][2]


class ArmIK:
    """Joint targets that put an arm's fingertips (the midpoint of its two finger pads) at a point
    with its gripper link at an orientation, solved on a scratch copy of the scene's kinematics."""

    def __init__(self, physics, iterations: int = 6, damping: float = 0.03, rotation_weight: float = 0.3):
        self.model = physics.model.ptr
        self.data = mujoco.MjData(self.model)
        self.iterations, self.damping, self.rotation_weight = iterations, damping, rotation_weight
        self.body = {s: self.model.body(f"vx300s_{s}/gripper_link").id for s in ARM_JOINTS}
        self.pads = {
            s: [self.model.geom(f"vx300s_{s}/10_{f}_gripper_finger").id for f in ("left", "right")]
            for s in ARM_JOINTS
        }

    def fingertips(self, data, side: str) -> np.ndarray:
        a, b = self.pads[side]
        return (data.geom_xpos[a] + data.geom_xpos[b]) / 2

    def solve(self, qpos: np.ndarray, side: str, target: np.ndarray, orientation: np.ndarray) -> np.ndarray:
        """The side's 6 joint targets from the joints `qpos` (the whole scene's) for a fingertip
        `target` (3,) and a gripper-link `orientation` (3, 3)."""
        d, joints, w = self.data, ARM_JOINTS[side], self.rotation_weight
        d.qpos[:] = qpos
        jac_pos, jac_rot = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        turn, rot_err = np.zeros(4), np.zeros(3)
        for _ in range(self.iterations):
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            tip = self.fingertips(d, side)
            mujoco.mju_mat2Quat(turn, (orientation @ d.xmat[self.body[side]].reshape(3, 3).T).ravel())
            mujoco.mju_quat2Vel(rot_err, turn, 1.0)
            mujoco.mj_jac(self.model, d, jac_pos, jac_rot, tip, self.body[side])
            jac = np.vstack([jac_pos[:, joints], w * jac_rot[:, joints]])
            err = np.concatenate([target - tip, w * rot_err])
            step = jac.T @ np.linalg.solve(jac @ jac.T + self.damping**2 * np.eye(6), err)
            d.qpos[joints] += np.clip(step, -0.2, 0.2)
        return d.qpos[joints].copy()


class TransferScript:
    """One scripted transfer: `reset` at the start of an episode (after `sim.reset`), then
    `action(physics, t)` every step t of `length`; the timeline is written for 8 s and stretched
    to the episode's length."""

    def __init__(self, physics):
        self.ik = ArmIK(physics)

    def reset(self, physics, cube: np.ndarray, length: int, rng: np.random.Generator) -> None:
        mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
        self.s = length / 400
        rest = cube[:3] - [0.0, 0.0, CUBE_REST]
        self.meet = MEET + rng.uniform(*MEET_JITTER)
        pitch = 30 + rng.uniform(-8, 8)
        start = {
            side: physics.named.data.xmat[f"vx300s_{side}/gripper_link"].reshape(3, 3).copy()
            for side in ARM_JOINTS
        }
        self.orientation = {
            "right": rotation(quat(0.0, -pitch)) @ start["right"],
            "left": rotation(quat(LEFT_ROLL, pitch)) @ start["left"],
        }
        self.left_start = self.ik.fingertips(physics.data.ptr, "left").copy()
        hold = self.meet + RIGHT_HOLD
        s = self.s
        self.right = [
            (0, self.ik.fingertips(physics.data.ptr, "right").copy(), 1.0),
            (90 * s, rest + [0.0, 0.0, 0.10], 1.0),
            (130 * s, rest, 1.0),
            (160 * s, rest, 0.0),
            (175 * s, rest, 0.0),
            (240 * s, hold, 0.0),
            (305 * s, hold, 0.0),
            (320 * s, hold, 1.0),
            (325 * s, hold, 1.0),
            (400 * s, self.meet + [0.15, 0.0, 0.05], 1.0),
        ]
        self.grasp = None

    def left(self, physics, t: float) -> tuple[np.ndarray, float]:
        """The left fingertips' target and gripper: park, come in on the cube where it hangs (its
        position read until just before closing), close, hold, retreat with it."""
        s, park = self.s, self.meet + LEFT_PARK
        if t < 160 * s:
            return self.left_start + (park - self.left_start) * (t / (160 * s)), 1.0
        if t < 240 * s:
            return park, 1.0
        if t < 270 * s:
            if self.grasp is None or t < 265 * s:
                self.grasp = sim.cube_pose(physics)[:3].astype(np.float64) + LEFT_GRASP
            return park + (self.grasp - park) * ((t - 240 * s) / (30 * s)), 1.0
        if t < 340 * s:
            return self.grasp, max(0.0, 1 - (t - 270 * s) / (30 * s))
        return self.grasp + np.array([-0.10, 0.0, 0.03]) * min(1.0, (t - 340 * s) / (60 * s)), 0.0

    def action(self, physics, t: int) -> np.ndarray:
        (pl, gl), (pr, gr) = self.left(physics, t), interpolate(self.right, t)
        qpos = physics.data.qpos
        left = self.ik.solve(qpos, "left", pl, self.orientation["left"])
        right = self.ik.solve(qpos, "right", pr, self.orientation["right"])
        return np.concatenate([left, [gl], right, [gr]]).astype(np.float32)
