"""A frame from a camera that is not quite the simulator's, brought back to the simulator's camera.

The pose head and the refiner (`refine.py`) read the block in the frame's pixels against
gym-pusht's own drawing: they assume the simulator's camera pose and its palette. A real camera
moves a little (a shift of one frame pixel is 5 px of the workspace, twice the fixed goal's
tolerance) and sees another light. `CameraRegistration` undoes both from the scene itself: the
arena, the goal's drawing and the agent (drawn where `observation.state` puts it) are known, so
the frame is registered against their drawing before the block is read.

- The camera's pose (`fit_camera`): a robust Gauss-Newton (Lucas-Kanade) fit of a warp on the
  three channels at once, coarse to fine. On a frame with no reading yet it is a shift against
  the scene drawn without the block, with Tukey's weights (the block differs from the drawing in
  some channel wherever it lies, so it weighs nothing); with a reading, a shift, a turn and a
  zoom against the scene with the block's surroundings left out, with Huber's weights. A lone
  frame is registered both ways in turn (`CameraKeypointEncoder.refined`); in a stream each frame
  starts from the last warp and the camera follows FOLLOW of the way, and a frame whose visible
  edges do not pin a shift down (the block over the goal) keeps the last warp.
- The light (`fit_light`): one gain and an offset per channel, fitted the same way to the whole
  drawing, the offsets first. A clipped pixel (0 or 255) says only that the true value lies
  beyond: it counts only where the fit would not have clipped it, and after the mapping back it
  takes the drawing's value where that lies beyond.

What it cannot undo: a change that is not a warp of the whole frame and one affine map of its
light (a lens's distortion, a shadow across part of the arena), nor a block drawn in other
colours than gym-pusht's.
"""

import cv2
import numpy as np

from lerobot_orbit.envs.pusht.render import FrameRenderer

# a block pose far outside the arena: the scene drawn without the block
NO_BLOCK = np.array([-1000.0, -1000.0, 0.0])
LK_PYRAMID = (4.0, 2.0, 0.0)  # the blur (sigma, frame pixels) of each round, coarse to fine
LK_STEPS = 20  # Gauss-Newton steps a round at most
STREAM_STEPS = 4  # from the last frame's warp: steps at full resolution only
FOLLOW = 0.3  # in a stream, the share of the way to each frame's warp the camera moves
MIN_SUPPORT = 1.5e5  # the fit's support (levels^2 / px^2) below which the warp is not moved
TUKEY = 4.685  # Tukey's biweight constant, in robust standard deviations of the residual
HUBER = 1.345  # Huber's constant, in robust standard deviations of the residual
MIN_SCALE = 8.0  # levels: the residual's scale at least (an edge a fraction of a pixel off stays in)
DEAD_ZONE = 0.15  # frame pixels: a warp that moves no corner this far is left out
BLOCK_MARGIN = 3  # frame pixels around the block's reading the camera's fit leaves out
RIDGE = 1.0  # Gauss-Newton's damping: a channel the sensor clipped everywhere keeps its offset
GAINS = (0.3, 3.0)  # the light's gain (contrast) is searched within these
GAIN_PRIOR = 1e4  # a gain other than 1 needs some evidence: a degenerate fit (one level seen) keeps 1
BORDER = 3  # frame pixels along the edge the fit leaves out
MIN_SEEN = 60  # frame pixels of a colour a channel must show for its own offset


def fit_camera(
    frame: np.ndarray,
    drawn: np.ndarray,
    warp: np.ndarray,
    motion: str,
    use: np.ndarray | None = None,
    light: tuple[float, np.ndarray] | None = None,
    gain_free: bool = True,
    robust: str = "tukey",
    levels: tuple[float, ...] = LK_PYRAMID,
    steps: int = LK_STEPS,
) -> tuple[np.ndarray, float, np.ndarray, float]:
    """(warp, gain, offset (3,), support) with frame(warp @ x) ~ gain * drawn(x) + offset per
    channel: robust Gauss-Newton (Lucas-Kanade, forward additive) on the three channels at once,
    its weights (`robust`: tukey or huber) recomputed every step, coarse to fine (`levels`, the
    blur of each round, at most `steps` steps a round). `motion`: none (the light alone), shift,
    or similarity (a shift, a turn and a zoom about the frame's centre). It starts from `warp`
    and `light` (gain, offset; None: gain 1, the median differences), the gain held unless
    `gain_free`. `support` is the smallest eigenvalue of the normal matrix of the shift: how well
    the scene's visible edges pin the camera down (0 for the light alone).

    What the drawing lacks (the block, before it is drawn) differs from it in some channel
    wherever it lies (grey-blue against the white arena or the green goal), so under Tukey's
    weights it weighs nothing; nor does a pixel outside `use` (H, W) bool. A pixel the sensor
    clipped counts only where the fit would not have clipped it."""
    h, w = frame.shape[:2]
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    xs = np.repeat((xs - centre[0])[..., None], 3, 2).ravel()
    ys = np.repeat((ys - centre[1])[..., None], 3, 2).ravel()
    channel = np.tile(np.arange(3), h * w)
    use = np.ones((h, w), bool) if use is None else use.copy()
    # the walls lie in the frame's border, where a moved camera's frame repeats its edge: left out
    use[:BORDER], use[-BORDER:], use[:, :BORDER], use[:, -BORDER:] = False, False, False, False
    if light is None:
        gain, offset = 1.0, np.array([np.median((frame[..., c] - drawn[..., c])[use]) for c in range(3)])
    else:
        gain, offset = float(light[0]), np.asarray(light[1], np.float64).copy()
    warp = warp.astype(np.float64).copy()
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    ones = np.ones((h, w), np.float32)
    high, low = (frame >= 254).astype(np.float32), (frame <= 1).astype(np.float32)
    offsets = [-(channel == c).astype(np.float64) for c in range(3)]
    support = 0.0
    for blur in levels if motion != "none" else (0.0,):
        t = (cv2.GaussianBlur(drawn, (0, 0), blur) if blur else drawn).reshape(-1).astype(np.float64)
        f = cv2.GaussianBlur(frame, (0, 0), blur) if blur else frame
        for _ in range(steps):
            w32 = warp.astype(np.float32)
            seen = cv2.warpAffine(f, w32, (w, h), flags=flags, borderMode=cv2.BORDER_REPLICATE)
            inside = cv2.warpAffine(ones, w32, (w, h), flags=flags) > 0.999
            valid = np.repeat((inside & use)[..., None], 3, 2).reshape(-1)
            r = seen.reshape(-1) - (gain * t + offset[channel])
            # a clipped pixel only bounds the value: no residual where the fit lies beyond the clip
            hi = cv2.warpAffine(high, w32, (w, h), flags=flags).reshape(-1) > 0.5
            lo = cv2.warpAffine(low, w32, (w, h), flags=flags).reshape(-1) > 0.5
            censored = (hi & (r < 0)) | (lo & (r > 0))
            r[censored] = 0.0
            valid = valid & ~censored
            scale = max(1.4826 * float(np.median(np.abs(r[valid]))), MIN_SCALE) if valid.any() else MIN_SCALE
            if robust == "tukey":  # what the drawing lacks weighs nothing
                wt = np.clip(1.0 - (r / (TUKEY * scale)) ** 2, 0.0, None) ** 2 * valid
            else:  # Huber: a far residual (an edge a pixel off, a colour off) still pulls
                wt = np.minimum(1.0, HUBER * scale / np.maximum(np.abs(r), 1e-9)) * valid
            geo = []
            if motion != "none":
                gx = cv2.Sobel(seen, cv2.CV_32F, 1, 0, ksize=3).reshape(-1) / 8.0
                gy = cv2.Sobel(seen, cv2.CV_32F, 0, 1, ksize=3).reshape(-1) / 8.0
                geo = [gx, gy]
            if motion == "similarity":
                geo += [gx * xs + gy * ys, gy * xs - gx * ys]
            jac = np.stack([*geo, -t if gain_free else np.zeros_like(t), *offsets], axis=1)
            jw = jac * wt[:, None]
            k = len(geo)
            # a prior of no contrast change: one level of the palette seen (the near-white arena
            # clipped) says nothing of a gain, only of an offset
            prior = np.zeros(jac.shape[1])
            prior[k] = GAIN_PRIOR if gain_free else 1.0
            normal = jw.T @ jac
            hess = normal + np.diag(prior) + RIDGE * np.eye(jac.shape[1])
            grad = jw.T @ r
            grad[k] += GAIN_PRIOR * (gain - 1.0) if gain_free else 0.0
            step = -np.linalg.solve(hess, grad)
            if k:
                support = float(np.linalg.eigvalsh(normal[:2, :2])[0])
            if motion != "none":
                warp[:, 2] += step[:2]
            if motion == "similarity":  # (1 + a, -b; b, 1 + a) about the centre
                a, b = warp[0, 0] - 1.0 + step[2], warp[1, 0] + step[3]
                linear = np.array([[1.0 + a, -b], [b, 1.0 + a]])
                warp[:, 2] += (warp[:, :2] - linear) @ centre
                warp[:, :2] = linear
            gain = float(np.clip(gain + step[k], *GAINS)) if gain_free else gain
            offset += step[k + 1 : k + 4]
            if np.abs(step[:k]).max(initial=0.0) < 1e-3 and np.abs(step[k + 1 :]).max() < 0.05:
                break
    return warp.astype(np.float32), gain, offset, support


def fit_light(
    frame: np.ndarray,
    drawn: np.ndarray,
    warp: np.ndarray,
    use: np.ndarray | None = None,
    steps: int = LK_STEPS,
) -> tuple[float, np.ndarray]:
    """(gain, offset (3,)) of the light at `warp`: the offsets alone first, with Tukey's weights (a
    brightness or a cast; the block or a colour the contrast moved weighs nothing), then the gain
    too, with Huber's (the colours a contrast moved pull it there; so does the block a little,
    when it is not drawn). A channel in which the frame shows fewer than MIN_SEEN pixels of a
    colour other than the arena's white unclipped (a brighter light saturates the goal's green in
    G) takes the other channels' mean offset: a common brightness is the likelier cause."""
    light = fit_camera(frame, drawn, warp, "none", use, gain_free=False, steps=steps)[1:3]
    gain, offset = fit_camera(frame, drawn, warp, "none", use, light, robust="huber", steps=steps)[1:3]
    seen = cv2.warpAffine(frame, warp, frame.shape[1::-1], flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP)
    colour = (seen > 1) & (seen < 254) & (drawn < 250)
    if use is not None:
        colour &= use[..., None]
    informed = colour.reshape(-1, 3).sum(0) >= MIN_SEEN
    if informed.any() and not informed.all():
        offset[~informed] = offset[informed].mean()
    return gain, offset


class CameraRegistration:
    """`registration(frame, agent_xy, pose, warp, stream)` -> (the frame as the simulator's camera
    would show it, uint8, and the (2, 3) warp found); `pose` the block's last reading (None: none
    yet), `warp` where the search starts; with `stream` (`warp` the last frame's), a few steps from
    it, and the camera follows FOLLOW of the way to what this frame shows."""

    def __init__(self, renderer: FrameRenderer, geometry: bool = True, light: bool = True):
        self.renderer, self.geometry, self.light = renderer, geometry, light
        self.size = renderer.size

    def __call__(
        self, frame: np.ndarray, agent_xy, pose=None, warp: np.ndarray | None = None, stream: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        scene = self.renderer(agent_xy, NO_BLOCK).astype(np.float32)  # the fixed scene and the agent
        # from the last frame's warp (a stream) the camera has moved little if at all: a few steps
        # at full resolution
        tracking = stream and warp is not None
        levels, steps = (LK_PYRAMID, LK_STEPS) if not tracking else ((0.0,), STREAM_STEPS)
        warp = np.eye(2, 3, dtype=np.float32) if warp is None else np.asarray(warp, np.float32).copy()
        frame = np.asarray(frame, dtype=np.float32)
        drawn, use = scene, None
        if pose is not None:  # the block drawn where it was read, and the camera fitted away from it
            drawn = self.renderer(agent_xy, pose).astype(np.float32)
            block = np.abs(drawn - scene).max(axis=2) > 0
            use = cv2.dilate(block.astype(np.uint8), np.ones((2 * BLOCK_MARGIN + 1,) * 2, np.uint8)) == 0
        if self.geometry:
            light = fit_light(frame, scene, warp, use, steps)
            start = warp
            if pose is None:  # Tukey's weights: the block, not drawn, weighs nothing
                found = fit_camera(frame, scene, warp, "shift", use, light, levels=levels, steps=steps)
            else:  # Huber's: an edge a pixel off still pulls; the block is left out by `use`
                found = fit_camera(
                    frame, scene, warp, "similarity", use, light, robust="huber", levels=levels, steps=steps
                )
            warp = found[0]
            if found[3] < MIN_SUPPORT:  # too few edges in view (the block over the goal): keep
                warp = start
            elif tracking:  # a camera that moved moves once: follow it, not each frame's noise
                warp = (start + FOLLOW * (warp - start)).astype(np.float32)
            linear, shift = warp[:, :2] - np.eye(2), warp[:, 2]
            if not np.isfinite(warp).all() or np.abs(linear).max() > 0.2 or np.abs(shift).max() > 8:
                warp = np.eye(2, 3, dtype=np.float32)  # a runaway fit: no camera is that far off
            corners = np.array([[0, 0, 1], [self.size, 0, 1], [0, self.size, 1], [self.size, self.size, 1]])
            if np.abs(corners @ (warp - np.eye(2, 3)).T).max() < DEAD_ZONE:
                warp = np.eye(2, 3, dtype=np.float32)  # resampling would blur more than it corrects
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        size = (self.size, self.size)
        aligned = cv2.warpAffine(frame, warp, size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
        if not self.light:
            return np.clip(np.rint(aligned), 0, 255).astype(np.uint8), warp
        # the light, on the registered frame against the whole drawing (the block's own colours
        # tell a channel the arena's white saturates)
        gain, offset = fit_light(aligned, drawn, np.eye(2, 3, dtype=np.float32), steps=steps)
        out = (aligned - offset.astype(np.float32)) / np.float32(gain)
        # a clipped pixel says only that the true value lies beyond: the drawing's, where it does
        out = np.where(aligned >= 254, np.maximum(out, drawn), out)
        out = np.where(aligned <= 1, np.minimum(out, drawn), out)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8), warp
