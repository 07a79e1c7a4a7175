"""The camera rig a depth model learnt on, and how far another camera is from it.

A metric monocular depth model is metric only for the camera it learnt on: it reads depth
from how large things look (the focal length) and where the ground meets them (the camera's
height and pitch). The shipped ``street`` model scores AbsRel 0.09 on frames of the robot's
rig and 0.75 on frames of the KITTI-like dataset rig. So a model records its rig
(:class:`Rig`: intrinsics at its input size, image size, camera height and pitch, vertical
field of view, stereo baseline), and :func:`compare_rigs` / :func:`check_rig` say where a
camera departs from it:

>>> model = Rig.from_fovy(40.0, 96, 320, camera_height=1.2, pitch_deg=15.0)
>>> camera = Rig.from_fovy(29.0, 96, 320, camera_height=1.65, pitch_deg=0.0)
>>> len(check_rig(model, camera))       # focal length, height, pitch
3

Tolerances (:data:`FOCAL_TOLERANCE`, :data:`HEIGHT_TOLERANCE_M`, :data:`PITCH_TOLERANCE_DEG`)
are added to the spread the model saw in training (``*_range``: each generated scene draws
its rig with some jitter), so a camera the model learnt on never counts as different. The
stereo baseline does not matter to monocular inference and is reported as information only.

Where the focal length is the only difference, the depth is off by ``f_camera / f_model``
(an object looks ``f_camera / f_model`` times larger, so the model puts it that much closer):
:attr:`RigComparison.focal_scale` is that factor, and the predicted-depth wrappers multiply it
in with ``rescale_focal=True``. Measured with the shipped ``street`` model in three street
navigation worlds (9 frames each), camera height and pitch kept, only ``fovy`` changed:
AbsRel 0.243 -> 0.093 at fovy 30 deg (factor 1.36) and 0.280 -> 0.094 at 50 deg (0.78),
against 0.080 on its own 40 deg; ``tests/depth/test_rig.py`` checks it on one world.

The package: ``camera_rig`` (:class:`Rig` as data, :func:`merge_rigs`), ``sources`` (the rig
of a dataset, a training run, a checkpoint) and ``comparison`` (the tolerances,
:func:`compare_rigs`, the warning); every name is importable from ``depth.rig``.
"""

from depth.rig.camera_rig import Rig, RigError, merge_rigs
from depth.rig.comparison import (
    BASELINE_TOLERANCE_M,
    FIX,
    FOCAL_TOLERANCE,
    HEIGHT_TOLERANCE_M,
    PITCH_TOLERANCE_DEG,
    PRINCIPAL_TOLERANCE,
    RigComparison,
    RigMismatchWarning,
    check_rig,
    compare_rigs,
    mismatch_message,
    side_by_side,
    warn_if_mismatch,
)
from depth.rig.sources import checkpoint_rig, dataset_rig, training_rig

__all__ = [
    "BASELINE_TOLERANCE_M",
    "FIX",
    "FOCAL_TOLERANCE",
    "HEIGHT_TOLERANCE_M",
    "PITCH_TOLERANCE_DEG",
    "PRINCIPAL_TOLERANCE",
    "Rig",
    "RigComparison",
    "RigError",
    "RigMismatchWarning",
    "check_rig",
    "checkpoint_rig",
    "compare_rigs",
    "dataset_rig",
    "merge_rigs",
    "mismatch_message",
    "side_by_side",
    "training_rig",
    "warn_if_mismatch",
]
