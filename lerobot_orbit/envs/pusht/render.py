"""gym-pusht's camera frame drawn again from a recorded state, without stepping the simulator.

A state-only collection (`--frames=false`, about 0.1 s an episode) records the agent position and
the block's keypoints of every frame. `FrameRenderer` draws the frame gym-pusht's camera showed in
that state: the same pygame drawing calls as `PushTEnv._draw` (pymunk's debug draw through
gym-pusht's `DrawOptions`) and the same `cv2.resize`, with the static part of the scene (the
goal's polygons) drawn once onto a background that each frame copies, the shapes drawn one by
one in the debug draw's order instead of walking the space, and the surface's bytes resized where
they lie instead of copied out through a transposed `surfarray` view (that copy was three
quarters of gym-pusht's render time). From an exact state the frame is gym-pusht's, byte for
byte; from a dataset's float32 keypoints a few edge pixels may differ. `tests/test_render.py`
holds it to the simulator's own frames; `benchmarks/render.py` prints its speed against
gym-pusht's render.
"""

from collections.abc import Callable

import cv2
import numpy as np
import pygame
import pymunk
import pymunk.pygame_util
from gym_pusht.envs.pymunk_override import DrawOptions
from pymunk.space_debug_draw_options import SpaceDebugColor

from lerobot_orbit.envs.pusht.sim import GOAL_POSE, make_env, pose_from_keypoints

SCREEN = 512


def place(env, agent_xy, block_pose) -> None:
    """Put gym-pusht's (unwrapped) agent at `agent_xy` and the block's body at `block_pose`
    (x, y, angle), with the shapes' world vertices updated, without stepping the simulator."""
    env.agent.position = (float(agent_xy[0]), float(agent_xy[1]))
    # the angle first: pymunk turns a body about its centre of gravity, so the position set after
    # it is where the body's origin ends up
    env.block.angle = float(block_pose[2])
    env.block.position = (float(block_pose[0]), float(block_pose[1]))
    for body in (env.agent, env.block):
        for shape in body.shapes:
            shape.cache_bb()  # the world-space vertices debug_draw reads


class FrameRenderer:
    """Draws gym-pusht frames (H, W, 3) uint8 from agent positions and block poses."""

    def __init__(self, image_size: int = 96, goal_pose=GOAL_POSE):
        self.env = make_env("state", image_size=image_size).unwrapped
        self.env.reset(seed=0)
        self.size = image_size
        self.screen = pygame.Surface((SCREEN, SCREEN))
        self.options = DrawOptions(self.screen)
        goal = self.env.get_goal_pose_body(np.asarray(goal_pose, dtype=np.float64))
        self.goal_polygons = []
        for shape in self.env.block.shapes:
            points = [
                pymunk.pygame_util.to_pygame(goal.local_to_world(v), self.screen)
                for v in shape.get_vertices()
            ]
            self.goal_polygons.append([*points, points[0]])
        self.goal_colour = pygame.Color("LightGreen")
        self.background = pygame.Surface((SCREEN, SCREEN))
        self.background.fill((255, 255, 255))
        for polygon in self.goal_polygons:
            pygame.draw.polygon(self.background, self.goal_colour, polygon)
        # what debug_draw draws, in its order (pymunk's spatial index: the block, the agent over
        # it, then the walls over both)
        shapes = self.env.space.shapes
        static = [s for s in shapes if s.body.body_type == pymunk.Body.STATIC]
        self.shapes = [s for s in shapes if s.body is self.env.block]
        self.shapes += [s for s in shapes if s.body is self.env.agent] + static
        # byte index of red, green and blue in a pixel of the (little-endian) 32-bit surface
        self.rgb = [shift // 8 for shift in self.screen.get_shifts()[:3]]

    def __call__(self, agent_xy, block_pose) -> np.ndarray:
        """The frame with the agent at `agent_xy` and the block's body at `block_pose` (x, y, angle)."""
        place(self.env, agent_xy, block_pose)
        self.screen.blit(self.background, (0, 0))
        for shape in self.shapes:
            self._draw(shape, self.options)
        # The surface's own bytes (no copy), resized in its 4-byte layout, then its R, G, B bytes
        # picked: a linear resize acts on each channel alone, so this is gym-pusht's frame.
        raw = self.screen.get_buffer()
        full = np.frombuffer(raw, np.uint8).reshape(SCREEN, self.screen.get_pitch() // 4, 4)[:, :SCREEN]
        small = cv2.resize(full, (self.size, self.size))
        del full, raw  # unlocks the surface for the next frame
        return np.ascontiguousarray(small[..., self.rgb])

    @staticmethod
    def _draw(shape, options: DrawOptions) -> None:
        """One shape as pymunk's debug draw hands it to `options` (fill: the shape's colour)."""
        fill = SpaceDebugColor(*shape.color)
        outline = options.shape_outline_color
        body = shape.body
        if isinstance(shape, pymunk.Circle):
            centre = body.local_to_world(shape.offset)
            options.draw_circle(centre, body.angle, shape.radius, outline, fill)
        elif isinstance(shape, pymunk.Segment):
            a, b = body.local_to_world(shape.a), body.local_to_world(shape.b)
            options.draw_fat_segment(a, b, shape.radius, outline, fill)
        elif isinstance(shape, pymunk.Poly):
            verts = [body.local_to_world(v) for v in shape.get_vertices()]
            options.draw_polygon(verts, shape.radius, outline, fill)
        else:
            raise TypeError(f"gym-pusht's scene has no {type(shape).__name__} shapes to draw.")

    def from_keypoints(self, agent_xy, keypoints) -> np.ndarray:
        """The frame of a dataset row: `observation.state` and `observation.environment_state`."""
        return self(agent_xy, pose_from_keypoints(keypoints))

    def rows(
        self, agent: np.ndarray, keypoints: np.ndarray, on_frame: Callable[[int], None] | None = None
    ) -> np.ndarray:
        """(N, H, W, 3) uint8 frames of N dataset rows (agent (N, 2), keypoints (N, 16))."""
        out = np.empty((len(agent), self.size, self.size, 3), np.uint8)
        for i in range(len(agent)):
            out[i] = self.from_keypoints(agent[i], keypoints[i])
            if on_frame is not None:
                on_frame(i)
        return out

    def close(self) -> None:
        self.env.close()


def render_rows(
    agent: np.ndarray,
    keypoints: np.ndarray,
    image_size: int = 96,
    on_frame: Callable[[int], None] | None = None,
) -> np.ndarray:
    """`FrameRenderer.rows` with a renderer of its own."""
    renderer = FrameRenderer(image_size)
    try:
        return renderer.rows(agent, keypoints, on_frame)
    finally:
        renderer.close()
