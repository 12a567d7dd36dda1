"""Module descriptions (paper Sec. 2.1): immutable kinematic trees and their inertial elements.

A module is a small kinematic tree: body 0 is the base (floating: 6 dof in the paper's coordinates
``[rho_dot world, omega body]``; or fixed to the world), every other body hangs on a revolute joint.
Rigidly attached parts (the arm's mount) are merged into their body. Inertias are stored as the 10
parameters about the body origin ``[m, m c (3), I_o (xx, yy, zz, xy, xz, yz)]``, in which every
rigid-body term is linear (spec 2.4) — so a *unit inertial element* (a unit point mass at a point of
a body, or a unit rotational inertia about a body's axes) gives exact regressor columns.

The numbers of the aerial manipulator are in :class:`PlantParams` (spec section 2).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Optional

import numpy as np


def inertia_params(mass: float, com, inertia_com) -> np.ndarray:
    """10 parameters about the body origin of a body with the given mass, COM and inertia about its COM."""
    c = np.asarray(com, float)
    Ic = np.asarray(inertia_com, float)
    Io = Ic + mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    return np.array([mass, *(mass * c), Io[0, 0], Io[1, 1], Io[2, 2], Io[0, 1], Io[0, 2], Io[1, 2]])


def point_mass_params(point, mass: float = 1.0) -> np.ndarray:
    """Inertial parameters of a point mass at ``point`` (body frame)."""
    return inertia_params(mass, point, np.zeros((3, 3)))


def rotational_params(diag) -> np.ndarray:
    """Inertial parameters of a pure rotational inertia diag(...) about the body axes (no mass)."""
    d = np.asarray(diag, float)
    return np.array([0.0, 0.0, 0.0, 0.0, d[0], d[1], d[2], 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Body:
    """A rigid body hanging on a revolute joint (or the base, ``parent = -1``).

    ``placement_R``, ``placement_p``: the joint frame in the parent body frame at zero joint angle;
    the body frame is the joint frame. ``axis``: unit joint axis in the body frame.
    """

    name: str
    parent: int
    inertia: tuple  # 10 parameters about the body origin
    placement_R: tuple = tuple(np.eye(3).ravel())
    placement_p: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class InertialElement:
    """A unit inertial element of one body of one module (a column of the regressor, Eq 21-22)."""

    name: str
    body: str
    params: tuple  # 10 parameters about the body origin, for theta_k = 1


@dataclass(frozen=True)
class TreeModule:
    """A module: a kinematic tree with a floating or fixed base.

    ``kind`` names the actuator model: "rotors" (thrusts along body +z, Eq 68), "joints" (one torque
    per joint), or "none". ``base_pose`` is the world pose (R, p) of a fixed base.
    """

    name: str
    floating: bool
    bodies: tuple  # of Body, bodies[0] is the base
    kind: str = "none"
    rotor_positions: tuple = ()  # (n, 3) body-frame positions, for kind "rotors"
    rotor_spin: tuple = ()  # +1/-1 drag-torque sign per rotor
    kappa: float = 0.0
    base_R: tuple = tuple(np.eye(3).ravel())
    base_p: tuple = (0.0, 0.0, 0.0)

    @property
    def n_joints(self) -> int:
        return len(self.bodies) - 1

    @property
    def nv(self) -> int:
        return (6 if self.floating else 0) + self.n_joints

    @property
    def n_xi(self) -> int:
        return 4 if self.floating else 0

    @property
    def n_u(self) -> int:
        if self.kind == "rotors":
            return len(self.rotor_positions)
        if self.kind == "joints":
            return self.n_joints
        return 0

    def body_index(self, name: str) -> int:
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise KeyError(f"module {self.name!r} has no body {name!r} (bodies: {[b.name for b in self.bodies]})")

    def rotor_wrench_map(self) -> np.ndarray:
        """6 x n map from rotor thrusts to the body wrench [torque; force] (spec 2.1); read-only, cached."""
        B = self.__dict__.get("_rotor_map")
        if B is None:
            B = self._build_rotor_map()
            B.setflags(write=False)
            self.__dict__["_rotor_map"] = B  # frozen dataclass: cache outside the fields
        return B

    def _build_rotor_map(self) -> np.ndarray:
        P = np.asarray(self.rotor_positions, float).reshape(-1, 3)
        B = np.zeros((6, len(P)))
        for i, p in enumerate(P):
            f = np.array([0.0, 0.0, 1.0])
            B[0:3, i] = np.cross(p, f) + np.array([0.0, 0.0, self.kappa * self.rotor_spin[i]])
            B[3:6, i] = f
        return B

    def with_inertias(self, inertias: dict[str, np.ndarray]) -> "TreeModule":
        """A copy whose bodies have the given 10-parameter inertias (by body name); others unchanged."""
        bodies = tuple(replace(b, inertia=tuple(np.asarray(inertias[b.name], float))) if b.name in inertias else b for b in self.bodies)
        return replace(self, bodies=bodies)


# ----------------------------------------------------------------------------- the paper's plant
@dataclass(frozen=True)
class PlantParams:
    """Every physical number of the aerial manipulator (spec section 2); field names = contract names."""

    m_uav: float = 5.0
    I_uav_xx: float = 0.10
    I_uav_yy: float = 0.10
    I_uav_zz: float = 0.20
    rotor_arm: float = 0.25
    kappa: float = 0.05
    thrust_min: float = 0.0
    thrust_max: float = 40.0
    damping_force: float = 0.1
    damping_torque: float = 0.01
    joint_friction: float = 0.005
    l1: float = 0.15
    l2: float = 0.07
    l3: float = 0.075
    l4: float = 0.1
    m_mount: float = 0.5
    m_link1: float = 0.4
    m_link2: float = 0.4
    m_link3: float = 0.4
    theta_M: float = 2.0
    payload_mass: float = 0.25
    payload_offset: float = 0.025
    gravity: float = 9.81

    def validate(self) -> None:
        """Raise ValueError naming the first non-physical parameter."""
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ValueError(f"parameter {f.name} = {v} is not finite")
        positive = ["m_uav", "I_uav_xx", "I_uav_yy", "I_uav_zz", "rotor_arm", "l1", "l2", "l3", "l4",
                    "m_mount", "m_link1", "m_link2", "m_link3"]
        for n in positive:
            if getattr(self, n) <= 0:
                raise ValueError(f"parameter {n} = {getattr(self, n)} must be > 0")
        for n in ["theta_M", "payload_mass", "damping_force", "damping_torque", "joint_friction", "gravity", "kappa"]:
            if getattr(self, n) < 0:
                raise ValueError(f"parameter {n} = {getattr(self, n)} must be >= 0")
        if self.thrust_max <= self.thrust_min:
            raise ValueError(f"parameter thrust_max = {self.thrust_max} must exceed thrust_min = {self.thrust_min}")
        I = sorted([self.I_uav_xx, self.I_uav_yy, self.I_uav_zz])
        if I[2] > I[0] + I[1] + 1e-12:
            raise ValueError("parameters I_uav_xx/yy/zz violate the triangle inequality of a rigid body")

    @classmethod
    def from_dict(cls, d: dict) -> "PlantParams":
        names = {f.name for f in fields(cls)}
        bad = [k for k in d if k not in names]
        if bad:
            raise ValueError(f"unknown plant parameter(s): {', '.join(bad)}")
        return cls(**{k: float(v) for k, v in d.items()})

    # exact map of the payload onto the estimated elements (spec 2.4)
    def theta_true(self) -> np.ndarray:
        """[theta_M, theta_m1, theta_m2, theta_i] equivalent to the true payload (spec 2.4)."""
        D = self.l4 + self.payload_offset
        mp = self.payload_mass
        return np.array([self.theta_M, mp * (1 - D / self.l4), mp * D / self.l4, mp * D * self.payload_offset])


def _rod_inertia(mass: float, length: float, along: int) -> np.ndarray:
    """Inertia about the COM of a thin rod along axis ``along`` (1e-5 about its own axis, spec 2.2)."""
    I = np.full(3, mass * length ** 2 / 12.0)
    I[along] = 1e-5
    return np.diag(I)


def uav_module(p: PlantParams, extra_mass: float = 0.0) -> TreeModule:
    """Module 1: the quadcopter as one rigid body ('+' layout, spec 2.1). ``extra_mass`` at the COM."""
    L = p.rotor_arm
    body = Body("uav", -1, tuple(inertia_params(p.m_uav + extra_mass, [0, 0, 0], np.diag([p.I_uav_xx, p.I_uav_yy, p.I_uav_zz]))))
    return TreeModule(
        name="uav", floating=True, bodies=(body,), kind="rotors",
        rotor_positions=((L, 0, 0), (0, L, 0), (-L, 0, 0), (0, -L, 0)),
        rotor_spin=(1.0, -1.0, 1.0, -1.0), kappa=p.kappa,
    )


def arm_bodies(p: PlantParams, payload: bool) -> tuple:
    """Bodies of the 3-DOF arm (spec 2.2): base (with the mount), link 1 (turret), links 2 and 3."""
    mount = inertia_params(p.m_mount, [0, 0, -p.l1 / 2], _rod_inertia(p.m_mount, p.l1, 2))
    link1 = inertia_params(p.m_link1, [p.l2 / 2, 0, 0], _rod_inertia(p.m_link1, p.l2, 0))
    link2 = inertia_params(p.m_link2, [0, 0, -p.l3 / 2], _rod_inertia(p.m_link2, p.l3, 2))
    link3 = inertia_params(p.m_link3, [0, 0, -p.l4 / 2], _rod_inertia(p.m_link3, p.l4, 2))
    if payload:
        link3 = link3 + point_mass_params([0, 0, -(p.l4 + p.payload_offset)], p.payload_mass)
    I = tuple(np.eye(3).ravel())
    return (
        Body("base", -1, tuple(mount)),
        Body("link1", 0, tuple(link1), I, (0.0, 0.0, -p.l1), (0.0, 0.0, 1.0)),
        Body("link2", 1, tuple(link2), I, (p.l2, 0.0, 0.0), (0.0, 1.0, 0.0)),
        Body("link3", 2, tuple(link3), I, (0.0, 0.0, -p.l3), (0.0, 1.0, 0.0)),
    )


def arm_module(p: PlantParams, payload: bool = False, floating: bool = True,
               base_R=None, base_p=None) -> TreeModule:
    """Module 2: the arm on a floating base (or, ``floating=False``, on a base fixed at (R, p))."""
    kw = {}
    if not floating:
        kw = dict(base_R=tuple(np.asarray(np.eye(3) if base_R is None else base_R, float).ravel()),
                  base_p=tuple(np.asarray([0, 0, 0] if base_p is None else base_p, float)))
    return TreeModule(name="arm", floating=floating, bodies=arm_bodies(p, payload), kind="joints", **kw)


def theta_elements(p: PlantParams) -> tuple:
    """The estimated unit elements theta = [theta_M, theta_m1, theta_m2, theta_i] (spec 2.4), with the
    module each belongs to: (module name, InertialElement)."""
    return (
        ("uav", InertialElement("theta_M", "uav", tuple(point_mass_params([0, 0, 0])))),
        ("arm", InertialElement("theta_m1", "link3", tuple(point_mass_params([0, 0, 0])))),
        ("arm", InertialElement("theta_m2", "link3", tuple(point_mass_params([0, 0, -p.l4])))),
        ("arm", InertialElement("theta_i", "link3", tuple(rotational_params([1.0, 1.0, 0.0])))),
    )
