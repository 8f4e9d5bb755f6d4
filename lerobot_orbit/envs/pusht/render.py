"""gym-pusht's camera frame drawn again from a recorded state, without stepping the simulator.

A state-only collection (`--frames=false`, about 0.1 s an episode) records the agent position and
the block's keypoints of every frame. `FrameRenderer` draws the frame gym-pusht's camera showed in
that state: the same pygame drawing calls as `PushTEnv._draw` (pymunk's debug draw through
gym-pusht's `DrawOptions`) and the same `cv2.resize`, with the static part of the scene (the
goal's polygons, and the walls, drawn again over a shape only when one reaches them) drawn once
onto a background that each frame copies, the shapes drawn one by one in the debug draw's order
instead of walking the space, and the surface's bytes resized where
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
from gym_pusht.envs.pymunk_override import DrawOptions, light_color
from pymunk.space_debug_draw_options import SpaceDebugColor

from lerobot_orbit.envs.pusht.sim import GOAL_POSE, make_env, pose_from_keypoints

SCREEN = 512
WALL_BAND = 16  # the walls (segments at 5 px from the border, 4 px wide) and a margin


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
        self.walls = [s for s in shapes if s.body.body_type == pymunk.Body.STATIC]
        self.shapes = [s for s in shapes if s.body is self.env.block]
        self.shapes += [s for s in shapes if s.body is self.env.agent]
        # the walls lie within WALL_BAND px of the border: drawn onto the background, and again
        # over the shapes only when one reaches into that band
        for shape in self.walls:
            self._draw(shape, DrawOptions(self.background))
        self._colours: dict = {}
        # byte index of red, green and blue in a pixel of the (little-endian) 32-bit surface
        self.rgb = [shift // 8 for shift in self.screen.get_shifts()[:3]]

    def __call__(self, agent_xy, block_pose) -> np.ndarray:
        """The frame with the agent at `agent_xy` and the block's body at `block_pose` (x, y, angle)."""
        place(self.env, agent_xy, block_pose)
        self.screen.blit(self.background, (0, 0))
        for shape in self.shapes:
            if isinstance(shape, pymunk.Poly):
                self._draw_block_part(shape)
            else:
                self._draw(shape, self.options)
        if any(self._near_border(shape) for shape in self.shapes):
            for shape in self.walls:
                self._draw(shape, self.options)
        # The surface's own bytes (no copy), resized in its 4-byte layout, then its R, G, B bytes
        # picked: a linear resize acts on each channel alone, so this is gym-pusht's frame.
        raw = self.screen.get_buffer()
        full = np.frombuffer(raw, np.uint8).reshape(SCREEN, self.screen.get_pitch() // 4, 4)[:, :SCREEN]
        small = cv2.resize(full, (self.size, self.size))
        del full, raw  # unlocks the surface for the next frame
        if self.rgb == [2, 1, 0]:  # the usual B, G, R, A byte order: one C call
            return cv2.cvtColor(small, cv2.COLOR_BGRA2RGB)
        return np.ascontiguousarray(small[..., self.rgb])

    def _draw_block_part(self, shape) -> None:
        """A polygon as gym-pusht's `DrawOptions.draw_polygon` draws it (its fill lightened, then
        each edge a 4 px line, a quad and two round caps), the same pygame calls with the
        colours worked out once: that method's Python is most of a frame's drawing."""
        if shape not in self._colours:
            fill = SpaceDebugColor(*shape.color)
            self._colours[shape] = (fill.as_int(), light_color(fill).as_int())
        fill, light = self._colours[shape]
        body, screen = shape.body, self.screen
        ps = [(round(v.x), round(v.y)) for v in (body.local_to_world(v) for v in shape.get_vertices())]
        pygame.draw.polygon(screen, light, [*ps, ps[0]])
        for i, p1 in enumerate(ps):
            p2 = ps[(i + 1) % len(ps)]
            pygame.draw.lines(screen, fill, False, [p1, p2], 4)
            o0, o1 = abs(p2[1] - p1[1]), abs(p2[0] - p1[0])
            if o0 == 0 and o1 == 0:
                continue
            scale = 2 / (o0 * o0 + o1 * o1) ** 0.5
            o0, o1 = round(o0 * scale), round(o1 * scale)
            quad = [
                (p1[0] - o0, p1[1] - o1),
                (p1[0] + o0, p1[1] + o1),
                (p2[0] + o0, p2[1] + o1),
                (p2[0] - o0, p2[1] - o1),
            ]
            pygame.draw.polygon(screen, fill, quad)
            pygame.draw.circle(screen, fill, p1, 2)
            pygame.draw.circle(screen, fill, p2, 2)

    @staticmethod
    def _near_border(shape) -> bool:
        bb = shape.bb  # the vertices' box; an outline reaches 2 px past it
        return min(bb.left, bb.bottom) < WALL_BAND or max(bb.right, bb.top) > SCREEN - WALL_BAND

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
