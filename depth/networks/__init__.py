"""Networks of BDEdepth: encoders, decoders, the DepthNet and the PoseNet.

* ``resnet_encoder`` / ``hrnet_encoder``: backbones with the full-scale branch (paper §III-C)
* ``grid_decoder``: the grid decoder (§III-C); ``unet_decoder``: Monodepth2's, for ablations
* ``depth_net``: ``DepthNetConfig``, ``DepthNet``, ``build_depth_net``
* ``pose_net``: Monodepth2's PoseNet
* ``weights``: safe reading and strict loading of weight files
"""

from depth.networks.depth_net import (
    BACKBONES,
    DECODERS,
    DepthNet,
    DepthNetConfig,
    build_depth_net,
    count_parameters,
    depth_net_from_config,
)
from depth.networks.pose_net import PoseNet
from depth.networks.weights import CheckpointError

__all__ = [
    "BACKBONES",
    "DECODERS",
    "CheckpointError",
    "DepthNet",
    "DepthNetConfig",
    "PoseNet",
    "build_depth_net",
    "count_parameters",
    "depth_net_from_config",
]
