"""gym-aloha's bimanual ViperX scenes, stepped without the per-step rendering of `AlohaEnv`.

`AlohaEnv.step` renders three 480x640 cameras on every step (about 180 ms). The physics alone
costs about 0.5 ms per 50 fps step, so the collector drives the dm_control tasks directly and
renders only the frames it stores, at the stored size.

Layout (gym-aloha): `agent_pos` / `action` are 14-D, per arm 6 joint positions (rad) then the
gripper (0 closed, 1 open); `physics.data.qpos[16:23]` is the cube's xyz and quaternion.
"""

import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; osmesa fails here

FPS = 50
N_SUB_STEPS = 10  # 0.02 s control step over MuJoCo's 0.002 s timestep
ARM_DIMS = 7  # 6 joints + gripper
GRIPPER_DIMS = (6, 13)  # absolute in every view
CUBE_QPOS = slice(16, 23)


def load():
    """(physics, task) of gym-aloha's joint-controlled `transfer_cube` scene."""
    from dm_control import mujoco
    from gym_aloha.constants import ASSETS_DIR
    from gym_aloha.tasks.sim import TransferCubeTask

    xml = ASSETS_DIR / "bimanual_viperx_transfer_cube.xml"
    return mujoco.Physics.from_xml_path(str(xml)), TransferCubeTask()


def reset(physics, task, cube_pose: np.ndarray) -> None:
    """Start pose of both arms, the cube at `cube_pose` (xyz + quaternion)."""
    from gym_aloha.tasks import sim

    sim.BOX_POSE[0] = cube_pose  # gym-aloha's joint task reads its cube pose from this global
    with physics.reset_context():
        task.initialize_episode(physics)
        physics.data.qpos[CUBE_QPOS] = cube_pose


def step(physics, task, action: np.ndarray) -> None:
    task.before_step(action, physics)
    physics.step(N_SUB_STEPS)
    task.after_step(physics)


def agent_pos(physics, task) -> np.ndarray:
    return task.get_qpos(physics).astype(np.float32)


def cube_pose(physics) -> np.ndarray:
    return physics.data.qpos[CUBE_QPOS].astype(np.float32).copy()


def render_top(physics, height: int, width: int) -> np.ndarray:
    return physics.render(height=height, width=width, camera_id="top")
