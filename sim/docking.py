"""Docking world (thesis Sec. 3.2, Fig. 3.1/3.2): a Nao walks to a docking position by vision.

World frame: the landmark's front sign stands at the origin; the robot starts on the -x side and
at yaw 0 faces +x, i.e. the landmark. The robot's pose is its torso (x, y) and heading yaw.

* Landmark: leading lights (Fig. 3.1), red (`landmark_color` paints them another colour, which
  the agent then sees only with a matching `target_color`). A lower triangle pointing up at x = 0
  and an upper triangle pointing down `landmark_depth` (default 0.25 m) behind it, `rear_scale`
  times the front one's size (default 1). Seen from the docking line (y = 0) their tips point at
  each other; from the side the rear triangle shifts against the front one (perspective), and
  both shrink with distance.
* Docking region: 8 cm across (|y| <= 0.04) and 20 cm deep (0.35 m <= -x <= 0.55 m); `dock_width`
  and `dock_depth` change it around the same centre (0.45 m).
* Start region: trapezoid with distance -x in [0.60, 0.60 + depth] and half-width
  0.10 + 0.15 (distance - 0.60). depth = 0.30 m ("simple", near the target) or
  0.30 + 1.20 d for "complex" with difficulty d in [0, 1] (up to 1.5 m deep at d = 1, the far
  edge at `start_far` = 2.1 m; another `start_far` scales the 1.20 m).
* Actions: forward, backward (0.12 m, `forward_step`), left, right sidesteps (0.05 m, `side_step`); with turn_actions also turn
  left / right (0.15 rad). A step displaces the whole robot, in its own frame, plus Gaussian noise
  (translation per axis, rotation). From the farthest start 13 forward + 6 sidesteps reach the
  region (19 <= 25 steps). The world is left-right symmetric; MIRROR_ACTIONS maps each action to
  its mirror image.
* Observation: the top camera's RGB frame (H x W x 3 uint8), what a robot sends. The network's
  32 x 10 input is made from it on the agent side (sim/preprocess.py, Sec. 3.2), with the grey level
  of `input_grey`.
* Starts (`reset(options=...)`): `start` "region" (the start trapezoid at the current difficulty,
  the thesis's), "close" (0.20-0.35 m, closer than the docking region: where an overshoot ends),
  "aliased" (off the line between the region's near edge and the simple region's far edge, heading
  at the landmark: the pose in which one frame shows the landmark centred, where most turn-action
  failures end) or "view" (anywhere from 0.20 m to the far edge of the full region, uniform in distance, with the
  landmark's centre in view: a look around for the view warm-up); `yaw_std` spreads the start
  heading ~ N(0, yaw_std). The Gymnasium seed of `reset` draws the pose and the step noise.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pybullet as p

from sim.drift import Drift, check_world, hue_rotated
from sim.nao import Nao
from sim.nao_model import CAMERA_VFOV_DEG
from sim.docking_config import (ACTION_NAMES, BACKWARD, DOCK_DEPTH, DOCK_WIDTH, FORWARD, FORWARD_STEP, LEFT, RIGHT,
                                SIDE_STEP, START_FAR, LANDMARK_RED, TURN_LEFT, TURN_RIGHT, DockingWorldConfig)
from sim.preprocess import centred_roi, docking_input, roi_box
from sim.world import room, static_box, static_cylinder, static_prism

START_KINDS = ("region", "close", "aliased", "view")
FORWARD_STEP_M = FORWARD_STEP  # the defaults; `forward_step` and `side_step` change them per world
SIDE_STEP_M = SIDE_STEP

# The default docking region (`dock_width`, `dock_depth` change it around the same centre).
DOCK_CENTRE = 0.45
DOCK_HALF_WIDTH = DOCK_WIDTH / 2
DOCK_NEAR, DOCK_FAR = DOCK_CENTRE - DOCK_DEPTH / 2, DOCK_CENTRE + DOCK_DEPTH / 2
START_NEAR = 0.60
START_HALF_WIDTH_NEAR, START_WIDENING = 0.10, 0.15
SIMPLE_DEPTH = 0.30
# Aliased starts: lateral offset up to this (m), heading at the landmark within this spread (rad,
# one step's rotation noise).
ALIASED_MAX_OFFSET, ALIASED_YAW_STD = 0.12, 0.02
COMPLEX_EXTRA_DEPTH = START_FAR - START_NEAR - SIMPLE_DEPTH  # 1.2 (`start_far` changes it per world)

RED = (*LANDMARK_RED, 1.0)  # the default `landmark_color`
TRIANGLE_WIDTH, TRIANGLE_HEIGHT, TRIANGLE_THICKNESS = 0.09, 0.07, 0.02
FRONT_TRIANGLE_BASE_Z, REAR_TRIANGLE_TIP_Z = 0.43, 0.52
# Walkable area (torso): the robot cannot walk into the landmark stand or the furniture.
WALK_X, WALK_Y = (-2.8, -0.20), (-1.0, 1.0)


class DockingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, config: DockingWorldConfig | None = None, *, render_mode: str | None = None,
                 difficulty: float | None = None, **settings):
        """`config`, or its fields as keyword arguments (DockingEnv(scenario="complex"))."""
        if config is not None and settings:
            raise ValueError("give a DockingWorldConfig or its fields, not both")
        config = config if config is not None else DockingWorldConfig(**settings)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.scenario, self.turn_actions, self.turn_step = config.scenario, config.turn_actions, config.turn_step
        self.landmark_depth, self.rear_scale = config.landmark_depth, config.rear_scale
        self.roi = centred_roi(config.roi_width)  # the camera columns the 32 x 10 input covers
        self.width, self.height = config.width, config.height
        self.step_noise = (config.step_noise_translation, config.step_noise_rotation)
        self.forward_step, self.side_step = config.forward_step, config.side_step
        # World variants (docs/notes/2026-12-18-docking-world-vs-thesis.md); the defaults give the
        # module constants exactly.
        self.complex_extra_depth = config.start_far - START_NEAR - SIMPLE_DEPTH
        self.dock_half_width = config.dock_width / 2
        self.dock_near, self.dock_far = DOCK_CENTRE - config.dock_depth / 2, DOCK_CENTRE + config.dock_depth / 2
        self.input_grey, self.target_color = config.input_grey, config.target_color
        self.landmark_rgba = (*config.landmark_color, 1.0)
        self.max_steps = config.max_steps
        self.render_mode = render_mode
        if config.scenario == "simple" and difficulty is not None:
            raise ValueError("difficulty only applies to scenario='complex'; the simple start region is fixed")
        # The complex scenario starts at full size unless told otherwise (e.g. by a curriculum).
        self.difficulty = 0.0 if config.scenario == "simple" else self._check_difficulty(1.0 if difficulty is None else difficulty)
        self.action_space = gym.spaces.Discrete(6 if self.turn_actions else 4)
        self.action_names = ACTION_NAMES[: self.action_space.n]
        self.observation_space = gym.spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        self.landmark_position = (0.0, 0.0)  # (x, y) m of the front sign; a drift moves it
        self.drift: Drift | None = None
        self._built_step_noise, self._built_landmark_rgba = self.step_noise, self.landmark_rgba
        # Fails with a clear message, before any client exists, if the resolution is too small.
        docking_input(np.zeros((self.height, self.width, 3), np.uint8), self.roi, self.input_grey,
                      self.target_color)
        self.client = p.connect(p.DIRECT)
        self._build_world()
        self.robot = Nao(self.client, position=(-START_NEAR, 0.0))
        self.robot.set_joints(Nao.STAND, instant=True)
        # Light from behind the robot, so the signs facing it are fully lit.
        self.robot.light = {"lightDirection": (-1.0, -0.4, 1.6), "lightAmbientCoeff": 0.6,
                            "lightDiffuseCoeff": 0.45, "lightSpecularCoeff": 0.0, "shadow": 0}
        self.last_frame: np.ndarray | None = None
        self._pose: tuple[float, float, float] | None = None
        self._steps = 0

    # ------------------------------------------------------------------------- world
    def _build_world(self) -> None:
        c = self.client
        # Leading lights: lower triangle pointing up (front), upper triangle pointing down (rear).
        w, h = TRIANGLE_WIDTH / 2, TRIANGLE_HEIGHT
        rw, rh, rx = w * self.rear_scale, h * self.rear_scale, self.landmark_depth
        self._signs = [  # the bodies a drift recolours, then with the poles and the stand those it moves
            static_prism(c, [(-w, 0.0), (w, 0.0), (0.0, h)], TRIANGLE_THICKNESS, (0.0, 0.0, FRONT_TRIANGLE_BASE_Z),
                         self.landmark_rgba),
            static_prism(c, [(-rw, rh), (0.0, 0.0), (rw, rh)], TRIANGLE_THICKNESS, (rx, 0.0, REAR_TRIANGLE_TIP_Z),
                           self.landmark_rgba)]
        grey = (0.55, 0.56, 0.58, 1.0)
        stand = [static_cylinder(c, 0.008, FRONT_TRIANGLE_BASE_Z, (0.012, 0.0, FRONT_TRIANGLE_BASE_Z / 2), grey),
                 static_cylinder(c, 0.008, REAR_TRIANGLE_TIP_Z + rh, (rx + 0.012, 0.0, (REAR_TRIANGLE_TIP_Z + rh) / 2),
                                 grey),
                 static_box(c, (0.2, 0.12, 0.01), (0.13, 0.0, 0.01), grey)]
        self._landmark_bodies = {body: p.getBasePositionAndOrientation(body, physicsClientId=c)
                                 for body in self._signs + stand}
        # Furniture; the reddish pieces (terracotta sofa, salmon armchair, maroon cushions) are
        # distractors that the colour threshold must reject.
        terracotta, salmon, maroon = (0.78, 0.45, 0.30, 1.0), (0.95, 0.60, 0.55, 1.0), (0.45, 0.12, 0.12, 1.0)
        wood, white, dark = (0.45, 0.30, 0.18, 1.0), (0.93, 0.93, 0.92, 1.0), (0.25, 0.25, 0.28, 1.0)
        static_box(c, (0.6, 0.3, 0.2), (-1.0, 1.45, 0.2), terracotta)  # sofa seat
        static_box(c, (0.6, 0.08, 0.4), (-1.0, 1.72, 0.4), terracotta)  # sofa back
        static_box(c, (0.12, 0.05, 0.1), (-0.8, 1.55, 0.5), maroon)  # cushion
        static_box(c, (0.35, 0.35, 0.22), (-0.3, -1.4, 0.22), salmon)  # armchair
        static_box(c, (0.35, 0.08, 0.45), (-0.3, -1.7, 0.45), salmon)
        static_box(c, (0.12, 0.05, 0.1), (-0.4, -1.3, 0.52), maroon)
        static_box(c, (0.4, 0.3, 0.02), (-2.2, -1.2, 0.72), wood)  # table top and legs
        for dx in (-0.35, 0.35):
            for dy in (-0.25, 0.25):
                static_box(c, (0.025, 0.025, 0.35), (-2.2 + dx, -1.2 + dy, 0.35), wood)
        static_box(c, (0.15, 0.5, 0.6), (0.82, 0.9, 0.6), white)  # shelf behind the landmark
        static_box(c, (0.12, 0.4, 0.03), (0.8, 0.9, 0.85), dark)
        static_box(c, (0.15, 0.45, 0.35), (0.82, -1.0, 0.35), wood)  # sideboard
        static_cylinder(c, 0.12, 0.35, (-2.6, 1.4, 0.175), dark)  # plant pot
        static_cylinder(c, 0.25, 0.5, (-2.6, 1.4, 0.6), (0.25, 0.5, 0.22, 1.0), collide=False)
        # The room last: TinyRenderer draws bodies in creation order and skips the shading of
        # pixels that fail the depth test, so near objects first save most of the wall's cost.
        room(c, (-3.0, 1.0), (-1.8, 1.8))

    # ------------------------------------------------------------------------- geometry
    @staticmethod
    def _check_difficulty(difficulty) -> float:
        d = float(difficulty)
        if not (0.0 <= d <= 1.0):
            raise ValueError(f"difficulty must be in [0, 1], got {difficulty!r}")
        return d

    def start_depth(self, difficulty: float | None = None) -> float:
        """Depth (m) of the start trapezoid."""
        if self.scenario == "simple":
            return SIMPLE_DEPTH
        d = self.difficulty if difficulty is None else self._check_difficulty(difficulty)
        return SIMPLE_DEPTH + self.complex_extra_depth * d

    @staticmethod
    def _start_half_width(distance: float) -> float:
        return START_HALF_WIDTH_NEAR + START_WIDENING * (distance - START_NEAR)

    def geometry(self, difficulty: float | None = None) -> dict:
        """Regions as (x, y) corner lists, for plots: docking region, start trapezoid, landmark."""
        far = START_NEAR + self.start_depth(difficulty)
        near_w, far_w = self._start_half_width(START_NEAR), self._start_half_width(far)
        near, far_dock, half = self.dock_near, self.dock_far, self.dock_half_width
        lx, ly = self.landmark_position
        return {
            "docking_region": [(-far_dock, -half), (-near, -half), (-near, half), (-far_dock, half)],
            "start_region": [(-far, -far_w), (-START_NEAR, -near_w), (-START_NEAR, near_w), (-far, far_w)],
            "landmark": [(lx, ly), (lx + self.landmark_depth, ly)],
        }

    def in_docking_region(self, x: float, y: float) -> bool:
        return abs(y) <= self.dock_half_width and self.dock_near <= -x <= self.dock_far

    def landmark_points(self) -> np.ndarray:
        """World corners (6, 3) of the two triangles' faces towards the robot."""
        w, h = TRIANGLE_WIDTH / 2, TRIANGLE_HEIGHT
        rw, rh = w * self.rear_scale, h * self.rear_scale
        x0, x1 = -TRIANGLE_THICKNESS / 2, self.landmark_depth - TRIANGLE_THICKNESS / 2
        zf, zr = FRONT_TRIANGLE_BASE_Z, REAR_TRIANGLE_TIP_Z
        corners = np.array([(x0, -w, zf), (x0, w, zf), (x0, 0, zf + h), (x1, -rw, zr + rh), (x1, rw, zr + rh), (x1, 0, zr)])
        return corners + np.array([*self.landmark_position, 0.0])

    def _project(self, points: np.ndarray) -> np.ndarray:
        """Pixel (row, col) of world points in the top camera; NaN for points behind it."""
        eye, rotation = self.robot.camera_pose("CameraTop")
        local = (points - eye) @ rotation  # columns: forward, left, up
        tan_v = math.tan(math.radians(CAMERA_VFOV_DEG) / 2)
        tan_h = tan_v * self.width / self.height
        with np.errstate(divide="ignore", invalid="ignore"):
            col = (0.5 - 0.5 * (local[:, 1] / local[:, 0]) / tan_h) * self.width
            row = (0.5 - 0.5 * (local[:, 2] / local[:, 0]) / tan_v) * self.height
        pixels = np.stack([row, col], axis=1)
        pixels[local[:, 0] <= 0.01] = np.nan
        return pixels

    def landmark_in_roi(self, whole: bool) -> bool:
        """Whether the landmark (all corners if `whole`, else its centre) projects into the ROI."""
        top, bottom, left, right = roi_box(self.height, self.width, self.roi)
        points = self.landmark_points()
        if not whole:
            points = points[[2, 5]].mean(axis=0, keepdims=True)  # between the two tips
        pixels = self._project(points)
        inside = (pixels[:, 0] >= top) & (pixels[:, 0] < bottom) & (pixels[:, 1] >= left) & (pixels[:, 1] < right)
        return bool(np.all(inside))

    # ------------------------------------------------------------------------- wear and tear
    def apply_drift(self, drift: Drift | None) -> None:
        """Change the world now, without a restart (sim/drift.py): move or recolour the landmark, or
        scale the step noise. Measured from the world as built; None restores it. The docking
        region stays where it is. The next observation shows the change."""
        check_world(drift, "docking")
        magnitude = drift.magnitude if drift is not None else 0.0
        kind = drift.kind if drift is not None else None
        shift = {"landmark_shift": (magnitude, 0.0), "landmark_sideways": (0.0, magnitude)}.get(kind, (0.0, 0.0))
        for body, (position, orientation) in self._landmark_bodies.items():
            p.resetBasePositionAndOrientation(body, [position[0] + shift[0], position[1] + shift[1], position[2]],
                                              orientation, physicsClientId=self.client)
        self.landmark_position = shift
        rgba = self._built_landmark_rgba
        if kind == "landmark_color":
            rgba = (*hue_rotated(rgba[:3], magnitude), rgba[3])
        self.landmark_rgba = rgba
        for body in self._signs:
            p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=self.client)
        factor = magnitude if kind == "step_noise" else 1.0
        self.step_noise = tuple(factor * std for std in self._built_step_noise)
        self.drift = drift
        if self._pose is not None:  # the robot's view of the changed world
            self._observe()

    # ------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        if "difficulty" in options:
            if self.scenario != "complex":
                raise ValueError("difficulty only applies to scenario='complex'; the simple start region is fixed")
            self.difficulty = self._check_difficulty(options.pop("difficulty"))
        start = options.pop("start", "region")
        if start not in START_KINDS:
            raise ValueError(f"start must be one of {START_KINDS}, got {start!r}")
        yaw_std = options.pop("yaw_std", 0.0)
        if isinstance(yaw_std, bool) or not isinstance(yaw_std, (int, float)) or not (
                math.isfinite(yaw_std) and 0.0 <= yaw_std <= 0.5):
            raise ValueError(f"yaw_std must be a number in [0, 0.5] rad, got {yaw_std!r}")
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; only 'difficulty', 'start' and 'yaw_std' are known")
        if start == "close":
            self._sample_close_pose(self.np_random)
        elif start == "aliased":
            self._sample_aliased_pose(self.np_random)
        elif start == "view":  # the nearest walkable distance to the far edge of the full region
            near = -WALK_X[1]
            full_depth = SIMPLE_DEPTH if self.scenario == "simple" else SIMPLE_DEPTH + self.complex_extra_depth
            self._sample_pose(self.np_random, near, START_NEAR - near + full_depth, float(yaw_std),
                              whole=False, by_area=False)
        else:
            self._sample_pose(self.np_random, START_NEAR, self.start_depth(), float(yaw_std))
        self._steps = 0
        return self._observe(), self._info()

    def _sample_pose(self, rng: np.random.Generator, near: float, depth: float, yaw_std: float,
                     whole: bool = True, by_area: bool = True) -> None:
        """Set a pose in the trapezoid (distance near..near + depth, the start region's
        half-width), uniform over its area (`by_area`) or uniform in distance and then in y,
        yaw ~ N(0, yaw_std), with the landmark in the ROI (all of it if `whole`, else its centre)."""
        far_half_width = self._start_half_width(near + depth)
        for _ in range(1000):  # rejection sampling
            distance = near + depth * rng.random()
            half_width = max(self._start_half_width(distance), DOCK_HALF_WIDTH)
            y = (far_half_width if by_area else half_width) * (2.0 * rng.random() - 1.0)
            if abs(y) > half_width:
                continue
            yaw = yaw_std * rng.standard_normal() if yaw_std > 0 else 0.0
            self._set_pose(-distance, y, yaw)
            if self.landmark_in_roi(whole=whole):
                return
        raise RuntimeError("no pose with the landmark in view")  # a bad edit of the geometry

    def _sample_close_pose(self, rng: np.random.Generator) -> None:
        """A start closer than the docking region (distance 0.20 m to its near edge, 0.35 m by default, |y| <= 0.10 m, yaw 0),
        where the robot ends up after walking past the region off the line: only a backward step
        gets it back. Not a thesis start (`reset(options={"start": "close"})`)."""
        near = -WALK_X[1]
        for _ in range(1000):
            distance = near + (self.dock_near - near) * rng.random()
            self._set_pose(-distance, START_HALF_WIDTH_NEAR * (2.0 * rng.random() - 1.0), 0.0)
            if self.landmark_in_roi(whole=False):
                return
        raise RuntimeError("no close pose with the landmark in view")

    def _sample_aliased_pose(self, rng: np.random.Generator) -> None:
        """A start off the line (dock half-width to ALIASED_MAX_OFFSET), from the docking region's near
        edge to the simple start region's far edge, turned towards the landmark (yaw = its bearing +
        N(0, ALIASED_YAW_STD)): the landmark looks centred although the robot is off the line; only the
        parallax of the two signs tells it apart. Not a thesis start (`reset(options={"start": "aliased"})`)."""
        far = START_NEAR + SIMPLE_DEPTH
        for _ in range(1000):
            distance = self.dock_near + (far - self.dock_near) * rng.random()
            offset = self.dock_half_width + (ALIASED_MAX_OFFSET - self.dock_half_width) * rng.random()
            y = offset if rng.random() < 0.5 else -offset
            yaw = math.atan2(-y, distance) + ALIASED_YAW_STD * rng.standard_normal()
            self._set_pose(-distance, y, yaw)
            if self.landmark_in_roi(whole=False):
                return
        raise RuntimeError("no aliased pose with the landmark in view")

    def step(self, action):
        if self._pose is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an int in [0, {self.action_space.n}), got {action!r}")
        action = int(action)
        forward = {FORWARD: self.forward_step, BACKWARD: -self.forward_step}.get(action, 0.0)
        left = {LEFT: self.side_step, RIGHT: -self.side_step}.get(action, 0.0)
        turn = {TURN_LEFT: self.turn_step, TURN_RIGHT: -self.turn_step}.get(action, 0.0)
        translation_std, rotation_std = self.step_noise
        forward += translation_std * self.np_random.standard_normal()
        left += translation_std * self.np_random.standard_normal()
        turn += rotation_std * self.np_random.standard_normal()
        x, y, yaw = self._pose
        cos, sin = math.cos(yaw), math.sin(yaw)
        x = min(max(x + cos * forward - sin * left, WALK_X[0]), WALK_X[1])
        y = min(max(y + sin * forward + cos * left, WALK_Y[0]), WALK_Y[1])
        yaw = math.atan2(math.sin(yaw + turn), math.cos(yaw + turn))
        self._set_pose(x, y, yaw)
        self._steps += 1
        obs = self._observe()
        success = self.in_docking_region(x, y)
        truncated = (not success) and self._steps >= self.max_steps
        return obs, float(success), success, truncated, self._info()

    def render(self):
        if self.render_mode == "rgb_array" and self.last_frame is not None:
            return self.last_frame.copy()
        return None

    def close(self):
        if self.client is not None:
            p.disconnect(self.client)
            self.client = None

    # ------------------------------------------------------------------------- internals
    def _set_pose(self, x: float, y: float, yaw: float) -> None:
        self._pose = (float(x), float(y), float(yaw))
        self.robot.set_base_pose(*self._pose)

    def _observe(self) -> np.ndarray:
        self.last_frame = self.robot.camera_frame("CameraTop", self.width, self.height)
        return self.last_frame

    def _info(self) -> dict:
        x, y, yaw = self._pose
        return {
            "pose": np.array(self._pose, dtype=np.float64),
            "success": self.in_docking_region(x, y),
            "in_view": self.landmark_in_roi(whole=False),
            "distance": float(math.hypot(x, y)),
            "difficulty": self.difficulty,
            "steps": self._steps,
        }


def benchmark(steps: int = 2000, seed: int = 0, scenario: str = "complex") -> dict:
    """Random-policy steps per second (wall clock and process CPU time), resets included."""
    import time

    env = DockingEnv(scenario=scenario)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
        if terminated or truncated:
            env.reset()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    env.close()
    return {"steps": steps, "steps_per_s_wall": steps / wall, "steps_per_s_cpu": steps / cpu}


if __name__ == "__main__":  # nice -n 10 .venv/bin/python -m sim.docking
    print(benchmark())
