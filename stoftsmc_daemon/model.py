"""Rigid-body model of the arm through pinocchio.

:class:`RobotModel` pairs one immutable ``pinocchio.Model`` with its own
``Data`` workspace (pinocchio's Model/Data split): the controller and the
simulated plant each build their own, so they never share scratch memory.
The controller's model is the configured URDF as is; the plant's is the same
URDF with the configured per-link mass and inertia errors applied.

Paper notation (eq. 1, 4): ``M(q)`` mass matrix, ``nle(q, v) = C(q, v) + g(q)``,
``f = -M⁻¹ nle``; pinocchio's ``aba(q, v, τ) = f + M⁻¹ τ`` is eq. 12's drift
term in one call.
"""

from __future__ import annotations

import copy
import hashlib
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from stoftsmc_base.errors import ConfigError

from .extras import MissingExtra

#: ``urdf: ur5``: the UR5 shipped inside the package (kinematics and inertias, no meshes; see robots/README.md)
UR5_PACKAGED = Path(__file__).resolve().parent / "robots" / "ur5.urdf"
UR5_URDF = "robots/ur_description/urdf/ur5_robot.urdf"


@cache
def example_robot_data_urdf(relative: str = UR5_URDF) -> Path:
    """Locate a URDF shipped by the installed ``example-robot-data`` distribution (the ``[meshes]`` extra)."""
    from importlib.metadata import PackageNotFoundError, distribution

    try:
        files = distribution("example-robot-data").files or []
    except PackageNotFoundError:
        raise MissingExtra(f"the UR5 meshes ({relative}) need example-robot-data, which is not installed: "
                           "pip install 'stoftsmc[meshes]'") from None
    for f in files:
        if str(f).endswith(relative):
            return Path(str(f.locate())).resolve()
    raise ConfigError(f"robot.urdf: example-robot-data is installed but has no {relative}")


def mesh_urdf() -> Path:
    """The UR5 URDF with its meshes, for a 3D view; the model itself never needs it."""
    return example_robot_data_urdf()


def resolve_urdf(name: str) -> Path:
    """``"ur5"`` → the packaged UR5 (:data:`UR5_PACKAGED`); anything else is a URDF file path."""
    if name == "ur5":
        return UR5_PACKAGED
    path = Path(name).expanduser()
    if not path.is_file():
        raise ConfigError(f"robot.urdf: no such URDF file {name!r}")
    return path.resolve()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class RobotModel:
    """One arm description and a private pinocchio workspace.

    Shapes: ``q``, ``v``, ``tau`` are ``(n,)`` float64 (rad, rad/s, N·m);
    mass matrices are ``(n, n)``. Methods return pinocchio's own buffers or
    fresh arrays as noted; callers copy what they keep. ``armature`` (kg·m², (n,)):
    the drives' reflected rotor inertia, on M's diagonal.
    """

    @classmethod
    def of_robot(cls, robot, urdf: str | Path | None = None) -> RobotModel:
        """The controller's model of a config's ``robot`` section: its URDF (or ``urdf``) and armature."""
        m = cls(robot.urdf if urdf is None else urdf, armature=robot.armature)
        m.joint_stiffness = getattr(robot, "joint_stiffness", None)
        m.motor_inertia = getattr(robot, "motor_inertia", None)
        return m

    def __init__(self, urdf: str | Path, mass_scale=None, inertia_scale=None, armature=None):
        path = resolve_urdf(str(urdf))
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ConfigError(f"robot.urdf: cannot load {path}: {str(exc).splitlines()[0]}") from None
        if model.nq != model.nv:
            raise ConfigError(f"robot.urdf: {path} has nq={model.nq} != nv={model.nv}; only revolute/prismatic joints are supported")
        self.urdf_path = path
        self.n = model.nv
        if mass_scale is not None or inertia_scale is not None:
            _scale_inertias(model, mass_scale, inertia_scale)
        self.model = model
        self.data = model.createData()
        if armature is not None:
            self.set_armature(armature)
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        self.effort_limit = np.array(model.effortLimit, dtype=np.float64)
        self.velocity_limit = np.array(model.velocityLimit, dtype=np.float64)
        self.lower = np.array(model.lowerPositionLimit, dtype=np.float64)
        self.upper = np.array(model.upperPositionLimit, dtype=np.float64)
        self.tool_frame = model.nframes - 1  # last frame of the chain: the tool / end-effector
        # the controller's model of elastic joints (robot.joint_stiffness, robot.motor_inertia); None = rigid
        self.joint_stiffness: np.ndarray | None = None
        self.motor_inertia: np.ndarray | None = None

    def set_armature(self, armature, field: str = "robot.armature") -> None:
        """[non-RT] The drives' reflected rotor inertia (kg·m², (n,)) on M's diagonal: crba, aba and
        computeMinverse add it. ``field`` names the config key in the error for a wrong length."""
        a = np.asarray(armature, dtype=np.float64)
        if a.shape != (self.n,):
            raise ConfigError(f"{field}: expected {self.n} values (one per joint of {self.urdf_path.name}), "
                              f"got {a.size}")
        self.model.armature = a.copy()
        self.data = self.model.createData()

    def with_armature(self, armature) -> RobotModel:
        """[non-RT] A copy of this model (own pinocchio workspace) with ``armature`` on M's diagonal."""
        other = copy.copy(self)
        other.model = pin.Model(self.model)
        other.set_armature(armature)
        return other

    # The three calls of the control tick. pinocchio writes into self.data and
    # returns a view of (or a fresh array over) it.

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """``M(q)`` (kg·m²), full and symmetric: pinocchio ≥ 4 fills both triangles.

        Returns pinocchio's own buffer, valid until the next call on this model.
        """
        return pin.crba(self.model, self.data, q)

    def nle(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``C(q, v) + g(q)`` (N·m)."""
        return pin.nonLinearEffects(self.model, self.data, q, v)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``g(q)`` (N·m)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics ``f + M⁻¹ τ`` (rad/s²), eq. 2 without ``d``."""
        return pin.aba(self.model, self.data, q, v, tau)

    def minverse(self, q: np.ndarray) -> np.ndarray:
        """``M(q)⁻¹``, full symmetric (pinocchio fills the upper triangle)."""
        pin.computeMinverse(self.model, self.data, q)
        mi = np.triu(self.data.Minv)
        return mi + np.triu(mi, 1).T

    # Geometry, for the plant's tool loads and Cartesian references (not per control tick).

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``(6, n)`` Jacobian of the tool frame, world-aligned, at the tool origin."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tool_frame]


def _scale_inertias(model: pin.Model, mass_scale, inertia_scale) -> None:
    """Apply per-link model errors: mass × s_m, rotational inertia about the CoM × s_I."""
    n = model.njoints - 1
    ms = np.ones(n) if mass_scale is None else np.asarray(mass_scale, dtype=float)
    js = np.ones(n) if inertia_scale is None else np.asarray(inertia_scale, dtype=float)
    if ms.shape != (n,) or js.shape != (n,):
        raise ConfigError(f"plant.mass_scale / inertia_scale: expected {n} values (one per link)")
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        model.inertias[j] = pin.Inertia(inertia.mass * ms[j - 1], inertia.lever.copy(), inertia.inertia * js[j - 1])
