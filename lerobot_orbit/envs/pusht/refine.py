"""Render and compare: the block's pose read off a gym-pusht frame to a fraction of a pixel.

A learned pose regressor (the `pose` encoder) reads the block from a 96 px frame to about 4 px;
gym-pusht's fixed goal asks for about 2.5 px and 0.03 rad. `PoseRefiner` starts from such a
reading and searches the block's pose (x, y, angle) for the one whose drawn frame
(`FrameRenderer`, gym-pusht's own drawing) matches the observed frame best, the agent drawn
where `observation.state` puts it. It is a pattern search over the three coordinates: steps of
2, 1 and 0.5 px (the angle's step is the turn that moves the T's far end by as much), the
squared pixel difference blurred at the coarsest step so that the first moves see the block's
overlap, not its edges alone. It reads only the frame and the agent's position, but it knows the
block's shape, colours and the camera, as a model-based pose refiner knows its object's mesh
and the camera's calibration: on another scene it needs that scene's drawing.
"""

import math

import cv2
import numpy as np

from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.envs.pusht.sim import local_keypoints, pose_from_keypoints, rotation

# (step in pixels, blur sigma in image pixels; 0: none), coarse to fine
SCHEDULE: tuple[tuple[float, float], ...] = ((2.0, 1.0), (1.0, 0.0), (0.5, 0.0))
# the angle's step per pixel of step: 1 / the T's reach from its body origin (about 60 px)
RAD_PER_PX = 1.0 / 60.0


def keypoints_of(pose: np.ndarray) -> np.ndarray:
    """(16,) block keypoints [x0, y0, ...] of a pose (x, y, angle), as gym-pusht computes them."""
    pose = np.asarray(pose, dtype=np.float64)
    return (local_keypoints() @ rotation(float(pose[2])).T + pose[:2]).reshape(-1)


class PoseRefiner:
    """`refiner(frame, agent_xy, pose)` -> the pose (3,) whose drawing best matches `frame`."""

    def __init__(self, image_size: int = 96, schedule=SCHEDULE, rad_per_px: float = RAD_PER_PX):
        self.renderer = FrameRenderer(image_size)
        self.size = image_size
        self.schedule, self.rad_per_px = tuple(schedule), rad_per_px
        self.renders = 0  # frames drawn so far (the cost)

    def loss(self, frame: np.ndarray, agent_xy, pose: np.ndarray, blur: float) -> float:
        diff = self.renderer(agent_xy, pose).astype(np.float32) - frame
        self.renders += 1
        if blur:
            diff = cv2.GaussianBlur(diff, (0, 0), blur)
        return float(np.square(diff).sum())

    def __call__(self, frame: np.ndarray, agent_xy, pose) -> np.ndarray:
        frame = np.asarray(frame)
        if frame.shape != (self.size, self.size, 3):
            raise ValueError(
                f"the refiner draws {self.size} x {self.size} RGB frames, got {frame.shape}: make it "
                "with the camera's size."
            )
        frame = frame.astype(np.float32)
        pose = np.asarray(pose, dtype=np.float64).copy()
        scale = np.array([1.0, 1.0, self.rad_per_px])
        for step, blur in self.schedule:
            best = self.loss(frame, agent_xy, pose, blur)
            moved = True
            while moved:  # each coordinate's first improving move, until none of this size helps
                moved = False
                for k in range(3):
                    for sign in (1.0, -1.0):
                        candidate = pose.copy()
                        candidate[k] += sign * step * scale[k]
                        value = self.loss(frame, agent_xy, candidate, blur)
                        if value < best:
                            best, pose, moved = value, candidate, True
                            break
        pose[2] = math.remainder(pose[2], 2 * math.pi)
        return pose

    def keypoints(self, frame: np.ndarray, agent_xy, keypoints: np.ndarray) -> np.ndarray:
        """Refined (16,) keypoints from a first reading of them."""
        return keypoints_of(self(frame, agent_xy, pose_from_keypoints(keypoints)))

    def close(self) -> None:
        self.renderer.close()
