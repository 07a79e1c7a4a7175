"""Building blocks for procedural scenes: textured materials, primitives, lights, the camera rig.

A scene is built with ``mujoco.MjSpec``; textures are generated PNGs kept in ``assets`` so
that ``scene.xml`` plus those files reload the exact same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from envs.textures import GENERATORS, encode_png

GEOM = mujoco.mjtGeom


def yaw_quat(yaw: float) -> list[float]:
    """MuJoCo quaternion (w, x, y, z) of a rotation by ``yaw`` radians about world z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def mat_to_quat(R: np.ndarray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).reshape(9))
    return q.tolist()


# Camera axes in the rig frame (x forward, y left, z up): MuJoCo's camera x is right (-y),
# its y is up (+z), and it looks down its -z, i.e. along +x.
_CAM_IN_RIG = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass
class RigConfig:
    """The stereo camera rig carried by the vehicle or robot."""

    height: float = 1.65
    """camera height above the rig origin (the ground), metres"""
    pitch_deg: float = 0.0
    """downward pitch of the cameras, degrees"""
    fovy_deg: float = 38.0
    """vertical field of view, degrees"""
    baseline: float = 0.54
    """stereo baseline (left camera ``cam2`` to right camera ``cam3``), metres"""


@dataclass
class SceneBuilder:
    """Accumulates an ``MjSpec`` with its texture assets and the obstacle list."""

    rng: np.random.Generator
    """layout stream: positions, sizes, colours"""
    tex_rng: np.random.Generator
    """texture stream: the procedural texture images"""
    name: str
    texture_size: int = 256
    spec: mujoco.MjSpec = field(default_factory=mujoco.MjSpec)
    assets: dict[str, bytes] = field(default_factory=dict)
    prefix: str = ""
    """put before every texture and material name (a builder adding to a built scene's spec)"""
    _n: int = 0
    _per_metre: dict = field(default_factory=dict)
    _sized: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.spec.modelname = self.name
        self.spec.visual.global_.offwidth = 1280
        self.spec.visual.global_.offheight = 1024
        self.spec.visual.quality.shadowsize = 2048
        self.spec.option.timestep = 0.01

    def _uid(self, prefix: str) -> str:
        self._n += 1
        return f"{self.prefix}{prefix}{self._n}"

    def material(
        self,
        kind: str,
        repeat: tuple[float, float] = (1.0, 1.0),
        uniform: bool = True,
        color=None,
        specular: float = 0.1,
        rgba=(1.0, 1.0, 1.0, 1.0),
    ) -> str:
        """A material with a freshly generated texture of ``kind`` (see ``envs.textures``).

        ``uniform=True`` means ``repeat`` is in repetitions per metre, so the pattern keeps
        its physical size on every geom. MuJoCo's own ``texuniform`` stretches textures on
        boxes, so :meth:`geom` derives a per-size material with explicit repeat counts."""
        kwargs = {} if color is None else {"color": color}
        image = GENERATORS[kind](self.tex_rng, self.texture_size, **kwargs)
        tex = self._uid(f"tex_{kind}_")
        fname = f"{tex}.png"
        self.assets[fname] = encode_png(image)
        self.spec.add_texture(name=tex, type=mujoco.mjtTexture.mjTEXTURE_2D, file=fname)
        name = self._uid(f"mat_{kind}_")
        self._make_material(name, tex, repeat, specular, rgba)
        if uniform:
            self._per_metre[name] = (tex, tuple(repeat), specular, tuple(rgba))
        return name

    def _make_material(self, name: str, tex: str, repeat, specular: float, rgba) -> None:
        mat = self.spec.add_material(name=name)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex
        mat.texrepeat = list(repeat)
        mat.texuniform = False
        mat.specular = specular
        mat.shininess = 0.1
        mat.reflectance = 0.0  # reflections are view-dependent: they break photometric losses
        mat.rgba = list(rgba)

    def _sized_material(self, name: str, kind, size) -> str:
        """The material ``name`` with repeat counts for a geom of ``kind`` and ``size``."""
        if name not in self._per_metre:
            return name
        tex, (du, dv), specular, rgba = self._per_metre[name]
        if kind == GEOM.mjGEOM_PLANE:
            return name  # planes tile per unit length correctly
        if kind == GEOM.mjGEOM_BOX:
            a, b = sorted(2.0 * np.asarray(size[:3]))[1:][::-1]  # the two largest extents
        elif kind == GEOM.mjGEOM_CYLINDER:
            a, b = 2 * math.pi * size[0], 2 * size[1]
        else:
            a = b = 2 * math.pi * size[0]
        repeat = (max(0.5, round(a * du * 2) / 2), max(0.5, round(b * dv * 2) / 2))
        key = (name, repeat)
        if key not in self._sized:
            self._sized[key] = self._uid(f"{name}_r")
            self._make_material(self._sized[key], tex, repeat, specular, rgba)
        return self._sized[key]

    def flat_material(self, rgba, specular: float = 0.3) -> str:
        mat = self.spec.add_material(name=self._uid("mat_flat_"))
        mat.rgba = list(rgba)
        mat.specular = specular
        mat.reflectance = 0.0
        return mat.name

    def geom(
        self, kind, pos, size, yaw: float = 0.0, material: str | None = None, quat=None, body=None
    ) -> None:
        """A static primitive (``kind`` a ``mjtGeom``) in the world (or ``body``)."""
        g = (body or self.spec.worldbody).add_geom()
        g.type = kind
        g.pos = list(pos)
        g.size = list(size) + [0.0] * (3 - len(size))
        g.quat = quat if quat is not None else yaw_quat(yaw)
        if material:
            g.material = self._sized_material(material, kind, g.size)
        g.contype = g.conaffinity = 1

    def box(self, pos, half_size, yaw: float = 0.0, material: str | None = None) -> None:
        self.geom(GEOM.mjGEOM_BOX, pos, half_size, yaw, material)

    def cylinder(self, pos, radius: float, half_height: float, material: str | None = None) -> None:
        self.geom(GEOM.mjGEOM_CYLINDER, pos, [radius, half_height], 0.0, material)

    def sphere(self, pos, radius: float, material: str | None = None) -> None:
        self.geom(GEOM.mjGEOM_SPHERE, pos, [radius], 0.0, material)

    def sun(self, direction, diffuse: float, ambient: float, shadows: bool = True) -> None:
        light = self.spec.worldbody.add_light()
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.dir = list(np.asarray(direction) / np.linalg.norm(direction))
        light.pos = [0.0, 0.0, 50.0]
        light.diffuse = [diffuse] * 3
        light.ambient = [ambient] * 3
        light.specular = [0.1] * 3
        light.castshadow = shadows

    def point_light(self, pos, diffuse: float, shadows: bool = False) -> None:
        light = self.spec.worldbody.add_light()
        light.type = mujoco.mjtLightType.mjLIGHT_POINT
        light.pos = list(pos)
        light.diffuse = [diffuse] * 3
        light.specular = [0.05] * 3
        light.castshadow = shadows

    def headlight(self, ambient: float, diffuse: float = 0.0) -> None:
        """MuJoCo's headlight moves with the camera: keep its ``diffuse`` at 0 for datasets,
        or shading changes from frame to frame and breaks photometric consistency."""
        self.spec.visual.headlight.ambient = [ambient] * 3
        self.spec.visual.headlight.diffuse = [diffuse] * 3
        self.spec.visual.headlight.specular = [0.0] * 3

    def skybox(self, top=(0.35, 0.55, 0.85), bottom=(0.85, 0.9, 0.95)) -> None:
        self.spec.add_texture(
            name="sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=list(top),
            rgb2=list(bottom),
            width=256,
            height=256,
        )

    def rig(self, rig: RigConfig, stereo: bool = True) -> None:
        """The camera rig: a mocap body ``rig`` (x forward, y left, z up, on the ground) with a
        pitched mount carrying ``cam2`` (left) and, with ``stereo``, ``cam3`` at ``baseline`` to
        its right, same orientation and intrinsics (a rectified pair)."""
        body = self.spec.worldbody.add_body(name="rig", mocap=True)
        mount = body.add_body(name="rig_mount", pos=[0.0, 0.0, rig.height])
        p = math.radians(rig.pitch_deg)
        # Pitch down by p: rotate about the rig's y axis (left) by +p.
        R_pitch = np.array(
            [[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]]
        )
        mount.quat = mat_to_quat(R_pitch)
        quat = mat_to_quat(_CAM_IN_RIG)
        mount.add_camera(name="cam2", pos=[0.0, 0.0, 0.0], quat=quat, fovy=rig.fovy_deg)
        if stereo:
            mount.add_camera(
                name="cam3", pos=[0.0, -rig.baseline, 0.0], quat=quat, fovy=rig.fovy_deg
            )
