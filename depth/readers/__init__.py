"""Readers of the real test sets of the paper's tables, each in its dataset's on-disk format.

=================  ===========================  ==========================================
module             dataset                      optional extra
=================  ===========================  ==========================================
``kitti``          KITTI raw, velodyne, improved  none
                   ground truth, split files
``make3d``         Make3D Test134                 none (MAT v5 via ``matfile``)
``nyuv2``          NYU Depth v2 labelled test     ``h5py`` for the HDF5 layouts; none for PNGs
``cityscapes``     Cityscapes disparity / camera  none
``matfile``        MATLAB level-5 .mat (numeric)  none
=================  ===========================  ==========================================

Every reader yields :class:`~depth.readers.common.RealSample` (uncropped image, depth in metres
with 0 = invalid); ``depth.protocols`` crops, resizes and scores.
"""

from depth.readers.common import RealSample

__all__ = ["RealSample"]
