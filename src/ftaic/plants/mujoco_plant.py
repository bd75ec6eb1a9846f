"""MuJoCo as the plant (``[plant] engine = "mujoco"``, docs/urdf.md#mujoco-as-the-plant): the
URDF the controller's Pinocchio model reads, compiled by MuJoCo and stepped with its own
integrator at the scenario's dt.

The conversion (:func:`mujoco_urdf`) keeps the URDF's bodies, inertias, joint axes and
damping as they are (``fusestatic="false"``, ``balanceinertia="false"``,
``inertiafromgeom="false"``), and rewrites only what MuJoCo cannot read: ``package://`` mesh
URIs become files of the installed description (example-robot-data's share folder, or a
folder of that package's name above the URDF), a collision mesh MuJoCo cannot load (``.dae``)
becomes its ``.stl``/``.obj`` sibling or is dropped (:attr:`MujocoPlant.dropped` says which),
visuals are dropped, locked joints become fixed (Pinocchio locks them at 0, where a fixed
joint holds its child), ``<mimic>`` is dropped (Pinocchio ignores it too).

What the internal plant has not, MuJoCo does not get either (:func:`configured`): no contacts,
joint limits or friction loss (all constraints off), gravity as the robot's (0 when the
torque interface compensates it), the robot's armature on each dof, and Euler without its
implicit damping (``eulerdamp`` off), so that MuJoCo's Euler is the semi-implicit step
q̇_{k+1} = q̇_k + dt q̈_k, q_{k+1} = q_k + dt q̇_{k+1}; ``simulation.integrator = "rk4"`` runs
MuJoCo's RK4. MuJoCo has no explicit Euler: ``"euler"`` runs its (semi-implicit) Euler.

``[[obstacles]]`` (docs/urdf.md#obstacles) add fixed boxes and spheres to the scene
(:func:`with_obstacles`) and turn contacts on between them and the arm's collision geometry
only (:func:`obstacle_contacts`: no self-collision, joint limits still off), without the
solver's warm start, so that a step depends on (q, q̇, u) alone.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftaic.errors import ConfigError
from ftaic.robots.base import Array, Robot
from ftaic.robots.pinocchio_robot import cmeel_share_dirs

#: mesh formats MuJoCo reads
MESH_FORMATS = (".stl", ".obj", ".msh")
HINT = "install the optional extra: pip install 'ftaic[panda]' (PyPI packages pin, example-robot-data, mujoco)"


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError:
        raise ConfigError(f"plant.engine: MuJoCo is not installed; {HINT}") from None
    return mujoco


def mesh_file(uri: str, urdf: Path) -> Path | None:
    """The file of a URDF mesh ``filename``: ``package://pkg/rest`` in a share folder or in
    a folder ``pkg`` above the URDF; a plain path from the URDF's folder. None if missing."""
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        roots = [share / package for share in cmeel_share_dirs()]
        roots += [parent for parent in urdf.parents if parent.name == package]
        candidates = [root / rest for root in roots]
    else:
        candidates = [urdf.parent / uri.removeprefix("file://")]
    return next((c.resolve() for c in candidates if c.is_file()), None)


def readable_mesh(path: Path | None) -> Path | None:
    """The mesh itself if MuJoCo reads its format, else a sibling of the same name in one it
    reads (``link1.dae`` → ``link1.stl``), else None."""
    if path is None:
        return None
    for candidate in (path, *(path.with_suffix(ext) for ext in MESH_FORMATS)):
        if candidate.suffix.lower() in MESH_FORMATS and candidate.is_file():
            return candidate
    return None


def mujoco_urdf(urdf: Path, locked: tuple[str, ...]) -> tuple[str, tuple[str, ...]]:
    """The URDF rewritten for MuJoCo's compiler (module docstring) and what was dropped
    (``"link: mesh"`` of each collision mesh MuJoCo cannot read)."""
    root = ET.parse(urdf).getroot()
    dropped: list[str] = []
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue
            uri = mesh.get("filename", "")
            found = readable_mesh(mesh_file(uri, urdf))
            if found is None:
                link.remove(collision)
                dropped.append(f"{link.get('name')}: {uri}")
            else:
                mesh.set("filename", str(found))
    for joint in root.iter("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
        if joint.get("name") in locked:
            joint.set("type", "fixed")
    for old in root.findall("mujoco"):
        root.remove(old)
    compiler = {"strippath": "false", "fusestatic": "false", "discardvisual": "true",
                "balanceinertia": "false", "inertiafromgeom": "false"}  # fmt: skip
    ET.SubElement(ET.SubElement(root, "mujoco"), "compiler", compiler)
    return ET.tostring(root, encoding="unicode"), tuple(dropped)


def configured(model: Any, dt: float, integrator: str, gravity: Array) -> Any:  # noqa: ANN401
    """The compiled model with the internal plant's physics (module docstring)."""
    mj = _mujoco()
    model.opt.timestep = dt
    model.opt.gravity[:] = gravity
    model.opt.integrator = mj.mjtIntegrator.mjINT_RK4 if integrator == "rk4" else mj.mjtIntegrator.mjINT_EULER
    off = mj.mjtDisableBit
    model.opt.disableflags |= off.mjDSBL_CONTACT | off.mjDSBL_CONSTRAINT | off.mjDSBL_EULERDAMP
    model.dof_frictionloss[:] = 0.0
    return model


def obstacle_name(i: int) -> str:
    return f"ftaic_obstacle_{i}"


def with_obstacles(text: str, obstacles: Any) -> Any:  # noqa: ANN401
    """The MuJoCo model of the converted URDF ``text`` with each ``[[obstacles]]`` entry a
    geom of the world body: a box of half-lengths ``size`` turned by ``rpy`` (extrinsic x,
    y, z), or a sphere of radius ``size[0]``, centred at ``position``."""
    mj = _mujoco()
    spec = mj.MjSpec.from_string(text)
    for i, o in enumerate(obstacles):
        geom = spec.worldbody.add_geom()
        geom.name = obstacle_name(i)
        geom.pos = list(o.position)
        if o.shape == "box":
            geom.type, geom.size = mj.mjtGeom.mjGEOM_BOX, list(o.size)
            quat = np.empty(4)
            mj.mju_euler2Quat(quat, np.asarray(o.rpy, dtype=float), "XYZ")
            geom.quat = quat
        else:
            geom.type, geom.size = mj.mjtGeom.mjGEOM_SPHERE, [o.size[0], 0.0, 0.0]
    return spec.compile()


def obstacle_contacts(model: Any, count: int) -> Any:  # noqa: ANN401
    """Contacts on, between the ``count`` obstacles and the arm only: MuJoCo pairs geoms a,
    b when contype_a & conaffinity_b or contype_b & conaffinity_a, so the arm's geoms get
    (1, 0) and the obstacles' (0, 1): arm–obstacle pairs, no arm–arm nor obstacle–obstacle.
    Joint limits stay off (as on the internal plant), and the solver starts cold each step."""
    mj = _mujoco()
    off = mj.mjtDisableBit
    model.opt.disableflags &= ~(off.mjDSBL_CONTACT | off.mjDSBL_CONSTRAINT)
    model.opt.disableflags |= off.mjDSBL_WARMSTART
    ids = [mj.mj_name2id(model, mj.mjtObj.mjOBJ_GEOM, obstacle_name(i)) for i in range(count)]
    model.geom_contype[:], model.geom_conaffinity[:] = 1, 0
    model.geom_contype[ids], model.geom_conaffinity[ids] = 0, 1
    model.jnt_limited[:] = False
    return model


def model_error_into(model: Any, dof: np.ndarray, mass: float, inertia: float, damping: float,
                     seed: int) -> None:  # noqa: ANN401  # fmt: skip
    """The true arm off the controller's model ([plant.model_error]): every moving link's mass
    m_b ← m_b (1 + s_b·mass), its principal inertias I_b ← I_b (1 + s'_b·inertia), each
    joint's damping d_j ← d_j (1 + s''_j·damping), the signs s = ±1 drawn from ``seed``: each
    parameter off by exactly its fraction (a zero damping stays zero)."""
    rng = np.random.default_rng(seed)
    links = np.flatnonzero(model.body_mass > 0)
    signs = rng.choice([-1.0, 1.0], size=(3, max(len(links), len(dof))))
    model.body_mass[links] *= 1.0 + mass * signs[0, : len(links)]
    model.body_inertia[links] *= (1.0 + inertia * signs[1, : len(links)])[:, None]
    model.dof_damping[dof] *= 1.0 + damping * signs[2, : len(dof)]


@dataclass(eq=False)
class MujocoPlant:
    """A URDF arm stepped by MuJoCo; q and q̇ in the controller's (Pinocchio's) joint order.

    Stateless between steps: each step writes (q, q̇, u) into its MjData, calls ``mj_step``
    and reads (q, q̇) back, so one MjData serves every trial of a batch."""

    model: Any
    #: the MuJoCo qpos and dof index of each of the controller's joints
    qpos: np.ndarray
    dof: np.ndarray
    #: the collision meshes MuJoCo could not read, ``"link: mesh"``
    dropped: tuple[str, ...] = ()
    ee_body: int = -1
    data: Any = field(init=False, repr=False)
    #: each trial's :meth:`contact_force` in the last :meth:`step` (N), (B,)
    last_contact_forces: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mj = _mujoco()
        self.data = mj.MjData(self.model)
        self.last_contact_forces = np.zeros(0)
        # the split step's two halves (mj_step2 integrates with Euler only: RK4 steps whole)
        euler = self.model.opt.integrator == mj.mjtIntegrator.mjINT_EULER
        self._begin = mj.mj_step1 if euler else mj.mj_kinematics
        self._end = mj.mj_step2 if euler else mj.mj_step
        identity = np.array_equal(self.qpos, np.arange(self.model.nq))
        self._in_order = identity and np.array_equal(self.dof, np.arange(self.model.nv))

    @classmethod
    def for_scenario(cls, scenario: Any, robot: Robot) -> MujocoPlant:  # noqa: ANN401
        """The plant of a scenario (its dt, integrator and ``[plant.model_error]``) for the
        controller's ``robot``."""
        sim, error = scenario.simulation, scenario.plant.model_error
        plant = cls.for_robot(robot, sim.dt, sim.integrator, tuple(scenario.obstacles))
        model_error_into(plant.model, plant.dof, error.mass, error.inertia, error.damping,
                         error.seed)  # fmt: skip
        return plant

    @classmethod
    def for_robot(cls, robot: Robot, dt: float, integrator: str = "semi_implicit",
                  obstacles: tuple = ()) -> MujocoPlant:  # fmt: skip
        """The plant of a Pinocchio arm (the Panda preset or ``robot.model = "urdf"``) in a
        scene with ``obstacles`` (``[[obstacles]]`` entries)."""
        from ftaic.robots.pinocchio_robot import PinocchioRobot

        if not isinstance(robot, PinocchioRobot):
            raise ConfigError("plant.engine: MuJoCo needs a URDF arm (robot.model = 'panda' "
                              "or 'urdf')")  # fmt: skip
        mj, pmodel = _mujoco(), robot.pinocchio_model
        text, dropped = mujoco_urdf(Path(robot.urdf), robot.locked)
        try:
            model = with_obstacles(text, obstacles) if obstacles else mj.MjModel.from_xml_string(text)
        except ValueError as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ConfigError(f"plant.engine: MuJoCo cannot compile {robot.urdf} ({first})") from None
        names = [pmodel.names[i] for i in range(1, pmodel.njoints)]
        ids = [mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, name) for name in names]
        if min(ids) < 0 or model.nv != robot.n:
            raise ConfigError(f"plant.engine: MuJoCo's joints of {robot.urdf} ({model.nv}) are not "
                              f"the controller's {names}")  # fmt: skip
        qpos, dof = model.jnt_qposadr[ids].copy(), model.jnt_dofadr[ids].copy()
        model = configured(model, dt, integrator, np.asarray(robot.gravity, dtype=float))
        if obstacles:
            model = obstacle_contacts(model, len(obstacles))
        model.dof_armature[dof] = np.asarray(pmodel.armature, dtype=float)
        ee = mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, robot.ee_frame)
        return cls(model, qpos, dof, dropped, int(ee))

    def _load(self, q: Array, dq: Array, u: Array) -> None:
        d = self.data
        if self._in_order:
            d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q, dq, u
        else:
            d.qpos[self.qpos], d.qvel[self.dof], d.qfrc_applied[self.dof] = q, dq, u

    def step_one(self, q: Array, dq: Array, u: Array) -> tuple[Array, Array]:
        """One ``mj_step`` from (q, q̇) under u (1-D arrays of n)."""
        self._load(q, dq, u)
        _mujoco().mj_step(self.model, self.data)
        d = self.data
        if self._in_order:
            return d.qpos.copy(), d.qvel.copy()
        return d.qpos[self.qpos].copy(), d.qvel[self.dof].copy()

    def observe(self, q: Array, dq: Array) -> Array:
        """Begin a step at (q, q̇): MuJoCo's kinematics there (``mj_step1``), and the end
        effector's position, what a camera sees now; :meth:`advance` ends the step."""
        if self.ee_body < 0:
            raise ConfigError("plant: the end effector is not a body of MuJoCo's model")
        d = self.data  # (mj_step1 reads no force: advance sets qfrc_applied)
        if self._in_order:
            d.qpos[:], d.qvel[:] = q, dq
        else:
            d.qpos[self.qpos], d.qvel[self.dof] = q, dq
        self._begin(self.model, d)
        return self.data.xpos[self.ee_body].copy()

    def advance(self, u: Array) -> tuple[Array, Array]:
        """End the step :meth:`observe` began under the torque u (``mj_step2``: together one
        ``mj_step``; RK4 steps whole); returns (q_{k+1}, q̇_{k+1})."""
        d = self.data
        if self._in_order:
            d.qfrc_applied[:] = u
        else:
            d.qfrc_applied[self.dof] = u
        self._end(self.model, d)
        if self._in_order:
            return d.qpos.copy(), d.qvel.copy()
        return d.qpos[self.qpos].copy(), d.qvel[self.dof].copy()

    def step(self, q: Array, dq: Array, u: Array, dt: float) -> tuple[Array, Array]:
        """(q_{k+1}, q̇_{k+1}) of each trial of (B, n) arrays; ``dt`` must be the model's."""
        if dt != self.model.opt.timestep:
            raise ConfigError(f"plant: MuJoCo's model steps {self.model.opt.timestep} s, not {dt}")
        q_next, dq_next = np.empty_like(q), np.empty_like(dq)
        forces = np.zeros(q.shape[0])
        for b in range(q.shape[0]):
            q_next[b], dq_next[b] = self.step_one(q[b], dq[b], u[b])
            forces[b] = self.contact_force() if self.data.ncon else 0.0
        self.last_contact_forces = forces
        return q_next, dq_next

    def contact_force(self) -> float:
        """The size of the obstacles' total contact force on the arm (N) in the step just
        ended by :meth:`advance` (0 without a contact; MuJoCo's ``mj_contactForce``)."""
        mj, d = _mujoco(), self.data
        total, wrench = np.zeros(3), np.empty(6)
        for i in range(d.ncon):
            mj.mj_contactForce(self.model, d, i, wrench)
            # in the contact frame, whose normal points from geom1 to geom2: one orientation
            # for every contact whichever of the pair is the arm (an obstacle has contype 0)
            sign = 1.0 if self.model.geom_contype[d.contact[i].geom1] == 0 else -1.0
            total += sign * (d.contact[i].frame.reshape(3, 3).T @ wrench[:3])  # contact → world
        return float(np.linalg.norm(total))

    def forward_dynamics(self, q: Array, dq: Array, u: Array) -> Array:
        """MuJoCo's q̈ at (q, q̇) under u (``mj_forward``), 1-D, in the controller's order."""
        self._load(q, dq, u)
        _mujoco().mj_forward(self.model, self.data)
        return self.data.qacc[self.dof].copy()

    def end_effector_position(self, q: Array) -> Array:
        """The end-effector body's origin in the world at q (MuJoCo's forward kinematics)."""
        if self.ee_body < 0:
            raise ConfigError("plant: the end effector is not a body of MuJoCo's model")
        self.data.qpos[self.qpos] = q
        _mujoco().mj_kinematics(self.model, self.data)
        return self.data.xpos[self.ee_body].copy()
