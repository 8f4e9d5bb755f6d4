"""Render and compare: the block's pose read off a gym-pusht frame to a fraction of a pixel.

A learned pose regressor (the `pose` encoder) reads the block from a 96 px frame to about 4 px;
gym-pusht's fixed goal asks for about 2.5 px and 0.03 rad. `PoseRefiner` starts from such a
reading and searches the block's pose for the one whose drawn frame (`FrameRenderer`,
gym-pusht's own drawing) matches the observed frame best, the agent drawn where
`observation.state` puts it. It is a pattern search over the block's centre (the mean of its
keypoints) and angle, turned about that centre so that a turn does not also move the block:
steps of 2, 1 and 0.5 px along x, y, the two diagonals and the angle (its step the turn that
moves the T's far end by as much), the squared pixel difference blurred at the coarsest step so
that the first moves see the block's overlap, not its edges alone. At 96 px the match is bumpy
at the scale of a pixel, so a lone reading keeps the best of seven searches started around the
head's reading. In a stream of frames (an episode) the search starts from the better of the
head's reading and the previous refined pose (`prior`): a block that did not move is read where
it was read, so its velocity reads as zero, not as two readings' difference. It reads only the
frame and the agent's position, but it knows the block's shape, colours and the camera, as a
model-based pose refiner knows its object's mesh and the camera's calibration: on another scene
it needs that scene's drawing.
"""

import math

import cv2
import numpy as np

from lerobot_orbit.envs.pusht.render import FrameRenderer
from lerobot_orbit.envs.pusht.sim import local_keypoints, pose_from_keypoints, rotation

# (step in pixels, blur sigma in image pixels; 0: none), coarse to fine
SCHEDULE: tuple[tuple[float, float], ...] = ((2.0, 1.0), (1.0, 0.0), (0.5, 0.0))
# the angle's step per pixel of step: about 1 / the T's reach from its centre (60-70 px)
RAD_PER_PX = 1.0 / 60.0
# the search's moves in (centre x, centre y, angle), each scaled by the step: the axes, then the
# diagonals of the plane (a block off along both axes is found in one move, not a zigzag)
_D = math.sqrt(0.5)
MOVES = tuple(
    np.array(m)
    for m in (
        (1.0, 0.0, 0.0),
        (-1.0, 0.0, 0.0),
        (0.0, 1.0, 0.0),
        (0.0, -1.0, 0.0),
        (0.0, 0.0, 1.0),
        (0.0, 0.0, -1.0),
        (_D, _D, 0.0),
        (-_D, -_D, 0.0),
        (_D, -_D, 0.0),
        (-_D, _D, 0.0),
    )
)
# where a lone reading's searches start, around the first reading (x px, y px, angle rad): at 96 px
# the match is bumpy at the scale of a pixel, and one search can stop a pixel short
STARTS = (
    (0.0, 0.0, 0.0),
    (2.5, 0.0, 0.0),
    (-2.5, 0.0, 0.0),
    (0.0, 2.5, 0.0),
    (0.0, -2.5, 0.0),
    (0.0, 0.0, 0.04),
    (0.0, 0.0, -0.04),
)


def keypoints_of(pose: np.ndarray) -> np.ndarray:
    """(16,) block keypoints [x0, y0, ...] of a pose (x, y, angle), as gym-pusht computes them."""
    pose = np.asarray(pose, dtype=np.float64)
    return (local_keypoints() @ rotation(float(pose[2])).T + pose[:2]).reshape(-1)


class PoseRefiner:
    """`refiner(frame, agent_xy, pose)` -> the pose (3,) whose drawing best matches `frame`."""

    def __init__(
        self, image_size: int = 96, schedule=SCHEDULE, rad_per_px: float = RAD_PER_PX, starts=STARTS
    ):
        self.renderer = FrameRenderer(image_size)
        self.size = image_size
        self.schedule, self.rad_per_px = tuple(schedule), rad_per_px
        self.starts = tuple(np.asarray(o, dtype=np.float64) for o in starts)
        self.renders = 0  # frames drawn so far (the cost)

    def loss(self, frame: np.ndarray, agent_xy, pose: np.ndarray, blur: float) -> float:
        diff = self.renderer(agent_xy, pose).astype(np.float32) - frame
        self.renders += 1
        if blur:
            diff = cv2.GaussianBlur(diff, (0, 0), blur)
        return float(np.square(diff).sum())

    def __call__(self, frame: np.ndarray, agent_xy, pose, prior=None) -> np.ndarray:
        """The refined pose (x, y, angle). With a `prior` (the last reading of a stream), one
        search from whichever of `pose` and `prior` matches the frame better; without one, a
        search from `pose` and from each of `starts` around it, the best match kept."""
        frame = np.asarray(frame)
        if frame.shape != (self.size, self.size, 3):
            raise ValueError(
                f"the refiner draws {self.size} x {self.size} RGB frames, got {frame.shape}: make it "
                "with the camera's size."
            )
        frame = frame.astype(np.float32)
        pose = np.asarray(pose, dtype=np.float64)
        if prior is not None:
            blur = self.schedule[0][1]
            prior = np.asarray(prior, dtype=np.float64)
            if self.loss(frame, agent_xy, prior, blur) <= self.loss(frame, agent_xy, pose, blur):
                pose = prior
            return self.search(frame, agent_xy, pose)[0]
        found = [self.search(frame, agent_xy, pose + offset) for offset in self.starts]
        return min(found, key=lambda pose_loss: pose_loss[1])[0]

    def search(self, frame: np.ndarray, agent_xy, pose: np.ndarray) -> tuple[np.ndarray, float]:
        """One pattern search from `pose`: the pose found and its loss at the finest step."""
        centre = local_keypoints().mean(0)  # the block's centre in its body frame

        def pose_of(q: np.ndarray) -> np.ndarray:  # (centre x, centre y, angle) -> pose
            return np.array([*(q[:2] - rotation(float(q[2])) @ centre), q[2]])

        q = np.array([*(pose[:2] + rotation(float(pose[2])) @ centre), pose[2]])
        best = math.inf
        for step, blur in self.schedule:
            best = self.loss(frame, agent_xy, pose_of(q), blur)
            moved = True
            while moved:  # the first improving move, until none of this size helps
                moved = False
                for move in MOVES:
                    candidate = q + step * move * np.array([1.0, 1.0, self.rad_per_px])
                    value = self.loss(frame, agent_xy, pose_of(candidate), blur)
                    if value < best:
                        best, q, moved = value, candidate, True
                        break
        pose = pose_of(q)
        pose[2] = math.remainder(pose[2], 2 * math.pi)
        return pose, best

    def keypoints(self, frame: np.ndarray, agent_xy, keypoints: np.ndarray) -> np.ndarray:
        """Refined (16,) keypoints from a first reading of them."""
        return keypoints_of(self(frame, agent_xy, pose_from_keypoints(keypoints)))

    def close(self) -> None:
        self.renderer.close()
