"""PointNav: drive the differential-drive robot to a goal given relative to it, seeing the world
through its forward camera (RGB and true depth), in the procedural ``indoor`` and ``street``
scenes. Registered as ``SimDepth/PointNav-Indoor-v0`` and ``SimDepth/PointNav-Street-v0``
(``envs.registration``); the manual is the docstring of :class:`PointNavEnv`."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.camera import CameraRenderer
from envs.config_tools import config_with
from envs.depth_encoding import DepthEncoding, depth_space, encode_depth
from envs.episodes import EpisodeSampler, map_base, top_down_map
from envs.nav_world import MAX_BODY_SPEED, GoalField, NavWorld, Pose2D, body_velocity, wrap_angle
from envs.occupancy import shortest_path
from envs.pointnav_config import DEFAULT_KEYS, OBS_KEYS, RENDER_MODES, PointNavConfig  # noqa: F401

POINTGOAL_MAX_M = 1000.0
"""Upper bound of the goal distance in ``pointgoal`` (beyond any scene's extent), metres."""

# Discrete actions (Habitat's PointNav set).
STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = range(4)
FORWARD_STEP_M = 0.25
TURN_STEP_RAD = math.radians(10.0)


class PointNavEnv(gym.Env[dict[str, np.ndarray], np.ndarray | np.int64]):
    """Point-goal navigation with a differential-drive robot in a procedural scene.

    ## Description
    Each episode places the robot at a random free pose and a goal at a random free point
    whose shortest collision-free path from the start is ``min_goal_distance`` to
    ``max_goal_distance`` metres long (checked on the scene's occupancy grid). The robot knows
    the goal's distance and bearing (GPS + compass, as Habitat's PointNav) and sees through its
    forward camera. Scenes: ``indoor`` (rooms, doorways, furniture) and ``street`` (a road
    segment closed by barriers, with cones, barrels and crates in the lanes and parked cars at
    its sides). A new scene is drawn from ``scene_seeds`` every ``episodes_per_scene`` resets.

    The robot moves kinematically (see ``envs.nav_world``): each action becomes a forward
    distance and a turn, driven in short sub-steps that stop at the first one that would touch
    an obstacle (a collision).

    ## Action Space
    Continuous (default), ``Box(-1, 1, (2,), float32)``:

    | index | action | unit after scaling |
    |---|---|---|
    | 0 | forward speed, times ``max_forward`` | m/s (negative: backwards) |
    | 1 | turn rate, times ``max_turn`` | rad/s (positive: left, counter-clockwise) |

    held for ``control_dt`` seconds; wheel speeds are clipped to the actuators' range (so a full
    turn while driving at full speed is slower than commanded). Out-of-range values are
    clipped to [-1, 1]; NaN or infinite values raise ``ValueError``.

    Discrete (``discrete_actions=True``), ``Discrete(4)``:

    | action | effect |
    |---|---|
    | 0 | stop: ends the episode (a success if within ``success_distance``) |
    | 1 | forward 0.25 m |
    | 2 | turn left 10° |
    | 3 | turn right 10° |

    ## Observation Space
    A ``Dict`` with the keys in ``obs_keys`` (default ``rgb``, ``depth``, ``pointgoal``):

    | key | space | meaning |
    |---|---|---|
    | ``rgb`` | ``Box(0, 255, (H, W, 3), uint8)`` | forward (left) camera image |
    | ``depth`` | ``Box(0, 255, (H, W, 1), uint8)`` | true depth of the same camera, ``255 * min(d, max_depth) / max_depth``; no surface reads 255 |
    | ``depth`` (``depth_encoding="float"``) | ``Box(0, 100, (H, W, 1), float32)`` | true planar depth in metres, 0 = no surface (100 m: the far plane) |
    | ``pointgoal`` | ``Box([0, -pi], [1000, pi], (2,), float32)`` | straight-line distance to the goal (m) and its bearing in the robot frame (rad, positive to the left) |
    | ``stereo_rgb`` | ``Box(0, 255, (H, W, 3), uint8)`` | right camera of the stereo pair |

    The uint8 depth is what SB3's ``MultiInputPolicy`` passes to its CNN without warnings (it
    divides by 255, so the CNN sees ``d / max_depth``); the float form is for analysis and for
    other learners (SB3 would treat it as a non-image).

    ## Rewards
    ``reward = progress + time + collision + success`` with

    | term | value | info key |
    |---|---|---|
    | progress | ``progress_weight * (previous - current shortest-path distance to the goal)`` | ``reward_progress`` |
    | time | ``-time_penalty`` every step | ``reward_time`` |
    | collision | ``-collision_penalty`` on a step that hit an obstacle | ``reward_collision`` |
    | success | ``+success_bonus`` on the step that succeeds | ``reward_success`` |

    ## Starting State
    A uniformly drawn free cell and heading; the goal as above. ``reset(options=...)`` may fix
    ``scene_seed`` (int), ``start`` (``(x, y, yaw)``) and ``goal`` (``(x, y)``); a start in an
    obstacle or a goal that cannot be reached from it raises ``ValueError``.

    ## Episode End
    Termination: continuous, on reaching ``success_distance`` of the goal (shortest-path
    distance); discrete, on ``stop`` (a success only within ``success_distance``); with
    ``terminate_on_collision``, also on a step that hits an obstacle short of the goal (a
    failure). Truncation is left to ``TimeLimit`` (500 steps for the registered ids).

    ## Info
    | key | meaning |
    |---|---|
    | ``is_success`` | the episode succeeded |
    | ``distance_to_goal`` | shortest-path distance to the goal, m |
    | ``spl`` | success weighted by path length, ``S * l / max(p, l)`` with ``l`` the shortest path from the start and ``p`` the path driven |
    | ``collisions`` | steps with a collision so far |
    | ``collided`` | this step hit an obstacle |
    | ``collision_ended`` | with ``terminate_on_collision``: this step's collision ended the episode |
    | ``path_length`` | distance driven so far, m |
    | ``reward_*`` | the reward terms above |
    | ``scene_seed`` | the seed of the current scene |
    | ``depth_true`` | with ``info_depth_true=True``: exact depth, float32 ``(H, W)`` m, 0 = none |

    ## Arguments
    ``PointNavEnv(config=PointNavConfig(...))``, or the fields of
    :class:`~envs.pointnav_config.PointNavConfig` as keywords (``PointNavEnv(scene="street",
    height=96)``, ``gym.make(env_id, discrete_actions=True)``); with both, the keywords replace
    the config's fields. The config (each field with its default and meaning) is
    :attr:`config`; a bad argument is a ``ValueError`` naming it.

    ## Version History
    * v0: first version.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(self, config: PointNavConfig | None = None, **fields: Any) -> None:
        cfg = self.config = config_with(PointNavConfig, config, fields)
        self.scene_name = cfg.scene
        self.height, self.width = int(cfg.height), int(cfg.width)
        self.obs_keys: tuple[str, ...] = tuple(cfg.obs_keys)
        self.depth_encoding: DepthEncoding = cfg.depth_encoding
        self.max_depth = cfg.depth_cap()
        self.discrete_actions = cfg.discrete_actions
        self.max_forward = float(min(cfg.max_forward, MAX_BODY_SPEED))
        self.max_turn, self.control_dt = float(cfg.max_turn), float(cfg.control_dt)
        self.success_distance = float(cfg.success_distance)
        self.progress_weight = float(cfg.progress_weight)
        self.time_penalty = float(cfg.time_penalty)
        self.collision_penalty = float(cfg.collision_penalty)
        self.success_bonus = float(cfg.success_bonus)
        self.min_goal_distance, self.max_goal_distance = cfg.goal_distances()
        self.scene_seeds: tuple[int, ...] = tuple(cfg.scene_seeds)
        self.episodes_per_scene = int(cfg.episodes_per_scene)
        self._world_kwargs = cfg.world_kwargs()
        self.info_depth_true = cfg.info_depth_true
        self.terminate_on_collision = bool(cfg.terminate_on_collision)
        self.blocked_straight_line = cfg.blocks_straight_line()
        self.start_clearance = float(cfg.start_clearance)
        self._collision_ended = False
        self.render_mode = cfg.render_mode

        self.action_space, self.observation_space = self._spaces()
        self._no_episode_yet()

    def _spaces(self) -> tuple[spaces.Space, spaces.Dict]:
        """The action space and the observation space of the chosen keys."""
        if self.discrete_actions:
            action: spaces.Space = spaces.Discrete(4)
        else:
            action = spaces.Box(-1.0, 1.0, (2,), np.float32)
        h, w = self.height, self.width
        obs = {
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "stereo_rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": depth_space(h, w, self.depth_encoding, self.max_depth),
            "pointgoal": spaces.Box(
                np.array([0.0, -math.pi], np.float32),
                np.array([POINTGOAL_MAX_M, math.pi], np.float32),
                (2,),
                np.float32,
            ),
        }
        return action, spaces.Dict({k: obs[k] for k in self.obs_keys})

    def _no_episode_yet(self) -> None:
        """The state before the first reset: no world, renderer or episode."""
        self.world: NavWorld | None = None
        self._ready = False  # an episode was reset and can be stepped
        self._planned_path: np.ndarray | None = None
        self._renderer: CameraRenderer | None = None
        self._world_seed: int | None = None
        self._episodes_in_scene = 0
        self._goal_field: GoalField | None = None
        self._frame_depth: np.ndarray | None = None

    # ------------------------------------------------------------------------------------
    # Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"scene_seed", "start", "goal"}
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; use scene_seed, start, goal"
            )
        if "scene_seed" in options:
            scene_seed = options["scene_seed"]
            if isinstance(scene_seed, bool) or not isinstance(scene_seed, (int, np.integer)):
                raise ValueError(f"scene_seed must be an integer >= 0, got {scene_seed!r}")
            if scene_seed < 0:
                raise ValueError(f"scene_seed must be >= 0, got {scene_seed}")
            scene_seed = int(scene_seed)
        if seed is not None:
            self._episodes_in_scene = 0  # a reseeded env starts a fresh scene sequence
        if "scene_seed" not in options:
            if self._world_seed is None or self._episodes_in_scene % self.episodes_per_scene == 0:
                scene_seed = self.scene_seeds[int(self.np_random.integers(len(self.scene_seeds)))]
            else:
                scene_seed = self._world_seed
        # A refused reset (bad start or goal) leaves no episode to step, and does not count
        # toward the scene's episodes_per_scene.
        self._ready = False
        self._load_scene(scene_seed)
        sampler = EpisodeSampler(
            self.world, self._world_seed, self.min_goal_distance, self.max_goal_distance,
            self.start_clearance, self.blocked_straight_line,
        )  # fmt: skip
        start, self._goal_field = sampler.draw(
            self.np_random, options.get("start"), options.get("goal")
        )
        self._episodes_in_scene += 1
        self._ready = True
        assert self.world is not None and self._goal_field is not None
        self.world.set_pose(start)
        self._start = start
        self._path = [start.xy]
        self._geodesic = self._goal_field.distance(start.x, start.y)
        self._shortest = self._geodesic
        self._path_length = 0.0
        self._collisions = 0
        self._collision_ended = False
        self._success = False
        self._planned_path: np.ndarray | None = None
        obs = self._get_obs()
        return obs, self._get_info(collided=False, reward_info=None)

    def step(
        self, action: np.ndarray | int
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.world is None or not self._ready:
            raise RuntimeError("call reset() before step() (the last reset was refused)")
        forward, turn, stop = self._decode_action(action)
        travelled, collided = self.world.move(forward, turn)
        pose = self.world.pose
        self._path_length += travelled
        self._collisions += int(collided)
        if travelled > 0:
            self._path.append(pose.xy)
        previous = self._geodesic
        self._geodesic = self._goal_field.distance(pose.x, pose.y)
        within = bool(self._geodesic <= self.success_distance)
        if self.discrete_actions:
            success, terminated = stop and within, stop
        else:
            success = terminated = within
        # Habitat-style: a collision ends the episode as a failure (unless it reached the goal).
        self._collision_ended = bool(collided and self.terminate_on_collision and not success)
        terminated = terminated or self._collision_ended
        self._success = success
        reward, reward_info = self._get_rew(previous - self._geodesic, collided, success)
        obs = self._get_obs()
        return obs, reward, terminated, False, self._get_info(collided, reward_info)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        if self._map_base is None:
            self._map_base = map_base(self.world)
        return top_down_map(
            self._map_base, self.world, self.shortest_path(), self._path,
            self._goal_field.goal, self.success_distance,
        )  # fmt: skip

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.world = None

    # ------------------------------------------------------------------------------------
    # Privileged state, for scripted baselines, tests and analysis (never in observations)

    @property
    def robot_pose(self) -> Pose2D:
        """The robot's ground pose ``(x, y, yaw)`` in the world frame."""
        if self.world is None:
            raise RuntimeError("call reset() first")
        return self.world.pose

    @property
    def goal(self) -> tuple[float, float]:
        """The goal ``(x, y)`` in the world frame, metres."""
        if self._goal_field is None:
            raise RuntimeError("call reset() first")
        return self._goal_field.goal

    def shortest_path(self) -> np.ndarray:
        """Waypoints ``(N, 2)`` of a shortest collision-free path from the episode's start to
        the goal on the grid (cell centres), metres."""
        if self._planned_path is None:
            path = shortest_path(self.world.free_space, (self._start.x, self._start.y), self.goal)
            self._planned_path = np.empty((0, 2)) if path is None else path
        return self._planned_path

    # ------------------------------------------------------------------------------------
    # Pieces

    def _decode_action(self, action: np.ndarray | int) -> tuple[float, float, bool]:
        """``(forward metres, turn radians, stop)`` of one action."""
        if self.discrete_actions:
            # An int, a NumPy integer, or a one-element integer array (shape () or (1,), as
            # vectorised policies hand them out).
            a = np.asarray(action)
            if a.size != 1 or not np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
                raise ValueError(
                    f"discrete action must be one integer in 0..3 (an int, a NumPy integer or "
                    f"a one-element integer array), got {action!r}"
                )
            a = int(a.reshape(-1)[0])
            if not 0 <= a < 4:
                raise ValueError(f"discrete action must be an integer in 0..3, got {action!r}")
            forward = FORWARD_STEP_M if a == MOVE_FORWARD else 0.0
            turn = {TURN_LEFT: TURN_STEP_RAD, TURN_RIGHT: -TURN_STEP_RAD}.get(a, 0.0)
            return forward, turn, a == STOP
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"continuous action must have 2 values, got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains NaN or infinite values: {action!r}")
        a = np.clip(a, -1.0, 1.0)
        v, w = body_velocity(a[0] * self.max_forward, a[1] * self.max_turn)
        return v * self.control_dt, w * self.control_dt, False

    def _get_rew(
        self, progress: float, collided: bool, success: bool
    ) -> tuple[float, dict[str, float]]:
        reward_info = {
            "reward_progress": float(self.progress_weight * progress),
            "reward_time": -self.time_penalty,
            "reward_collision": -self.collision_penalty if collided else 0.0,
            "reward_success": self.success_bonus if success else 0.0,
        }
        return float(sum(reward_info.values())), reward_info

    def _get_obs(self) -> dict[str, np.ndarray]:
        assert self.world is not None and self._renderer is not None
        if "rgb" in self.obs_keys:
            # the depth pass only where the depth is observed or reported
            need_depth = "depth" in self.obs_keys or self.info_depth_true
            frame = self._renderer.render(self.world.data, "robot/cam2", depth=need_depth)
            rgb, self._frame_depth = frame.rgb, frame.depth
        else:  # the lit pass is half of a step's time
            self._frame_depth = self._renderer.render_depth(self.world.data, "robot/cam2")
        obs: dict[str, np.ndarray] = {}
        for key in self.obs_keys:
            if key == "rgb":
                obs[key] = rgb
            elif key == "depth":
                obs[key] = encode_depth(self._frame_depth, self.depth_encoding, self.max_depth)
            elif key == "pointgoal":
                obs[key] = self._pointgoal()
            else:
                obs[key] = self._renderer.render(self.world.data, "robot/cam3", depth=False).rgb
        return obs

    def _pointgoal(self) -> np.ndarray:
        pose = self.world.pose
        gx, gy = self._goal_field.goal
        dist = math.hypot(gx - pose.x, gy - pose.y)
        bearing = wrap_angle(math.atan2(gy - pose.y, gx - pose.x) - pose.yaw)
        # float32 rounding is monotone, so the values stay inside the float32 bounds.
        return np.array([dist, bearing], np.float32)

    def _get_info(self, collided: bool, reward_info: dict[str, float] | None) -> dict[str, Any]:
        spl = 0.0
        if self._success:
            spl = self._shortest / max(self._path_length, self._shortest, 1e-9)
        info: dict[str, Any] = {
            "is_success": bool(self._success),
            "distance_to_goal": float(self._geodesic),
            "spl": float(spl),
            "collisions": int(self._collisions),
            "collided": bool(collided),
            "collision_ended": bool(self._collision_ended),
            "path_length": float(self._path_length),
            "scene_seed": self._world_seed,
        }
        if reward_info is not None:
            info.update(reward_info)
        if self.info_depth_true:
            info["depth_true"] = self._frame_depth.copy()
        return info

    # ------------------------------------------------------------------------------------
    # Scenes and episodes

    def _load_scene(self, seed: int) -> None:
        if self.world is not None and seed == self._world_seed:
            return
        world = NavWorld(self.scene_name, seed, **self._world_kwargs)  # may raise: keep the old
        renderer = CameraRenderer(world.model, self.height, self.width)
        if self._renderer is not None:
            self._renderer.close()
        self.world, self._renderer = world, renderer
        self._world_seed = seed
        self._episodes_in_scene = 0
        self._map_base: np.ndarray | None = None
