"""The policy's feature extractor: a small CNN on the depth (or RGB) image beside the goal
vector (:class:`DepthGoalExtractor`)."""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

import envs  # noqa: F401  (registers the SimDepth ids)


class DepthGoalExtractor(BaseFeaturesExtractor):
    """A small CNN on the image observation beside an encoding of the goal vector.

    Input (after SB3's preprocessing): the image ``(B, C, H, W)`` in [0, 1] (depth: ``d /
    max_depth``; C = 1 for depth, 3 for RGB) and ``pointgoal`` ``(B, 2)`` (metres, radians).
    Output ``(B, cnn_dim + 32)``: the CNN's features and ``(log1p(distance), cos, sin of the
    bearing)`` of the goal (and of the planner's ``waypoint``, where the space has one)
    through a linear layer. ``pool`` > 1: the CNN reads the image pooled by that factor
    (depth: each block's nearest reading, level 0 being none, so that a thin obstacle is not
    averaged away). Any image of at least 16 x 16 after pooling works (adaptive pooling).
    """

    def __init__(self, observation_space: spaces.Dict, cnn_dim: int = 256, pool: int = 1) -> None:
        image_key = "depth" if "depth" in observation_space.spaces else "rgb"
        c, h, w = observation_space[image_key].shape
        if pool < 1 or h // pool < 16 or w // pool < 16:
            raise ValueError(
                f"--image-pool {pool} leaves the {h}x{w} image smaller than 16x16; use 1 to "
                f"{max(1, min(h, w) // 16)}"
            )
        super().__init__(observation_space, features_dim=cnn_dim + 32)
        self.image_key, self.pool = image_key, int(pool)
        self.cnn = torch.nn.Sequential(
            torch.nn.Conv2d(c, 32, 8, stride=4, padding=2),
            torch.nn.ReLU(),
            torch.nn.Conv2d(32, 64, 4, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Conv2d(64, 64, 3, stride=1, padding=1),
            torch.nn.ReLU(),
            torch.nn.AdaptiveAvgPool2d((3, 8)),
            torch.nn.Flatten(),
            torch.nn.Linear(64 * 3 * 8, cnn_dim),
            torch.nn.ReLU(),
        )
        self.vectors = (
            ("pointgoal", "waypoint") if "waypoint" in observation_space.spaces else ("pointgoal",)
        )
        # The planner's own action (the residual waypoint): two numbers in [-1, 1], as they are.
        self.actions = ("planner_action",) if "planner_action" in observation_space.spaces else ()
        n_in = 3 * len(self.vectors) + 2 * len(self.actions)
        self.goal = torch.nn.Sequential(torch.nn.Linear(n_in, 32), torch.nn.ReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        polar = []
        for key in self.vectors:
            dist, bearing = obs[key][:, 0], obs[key][:, 1]
            polar += [torch.log1p(dist), torch.cos(bearing), torch.sin(bearing)]
        goal = torch.cat([torch.stack(polar, 1), *(obs[k] for k in self.actions)], 1)
        image = obs[self.image_key]
        if self.pool > 1:
            if self.image_key == "depth":  # the nearest reading of each block (0: none)
                image = torch.where(image > 0, image, torch.ones_like(image))
                image = -torch.nn.functional.max_pool2d(-image, self.pool, ceil_mode=True)
            else:
                image = torch.nn.functional.avg_pool2d(image, self.pool, ceil_mode=True)
        return torch.cat([self.cnn(image), self.goal(goal)], 1)
