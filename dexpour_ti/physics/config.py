"""Configuration of the particle physics world (frozen dataclasses, SI units)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field


class Liquid(enum.IntEnum):
    """What the mug contains: rigid proxy spheres (the paper's APA) or Position Based Fluids."""

    PROXY = 1
    FLUID = 0


@dataclass(frozen=True, kw_only=True)
class MugGeometry:
    """A thin-walled open cylinder with a bottom, standing on its bottom face in its own frame.

    The mug frame's origin is the centre of the outer bottom face, z along the axis.
    """

    outer_radius: float = 0.042
    """Outer radius [m] (the paper: 8.4 cm diameter)."""
    height: float = 0.18
    """Outer height [m]."""
    wall_thickness: float = 0.003
    """Side wall thickness [m]."""
    bottom_thickness: float = 0.005
    """Bottom thickness [m]."""
    material_density: float = 1200.0
    """[kg/m^3]; 1200 is acrylic (PMMA 1180): a 0.19 kg mug. Ceramic (about 2300) is twice that."""

    def __post_init__(self) -> None:
        if not (0 < self.wall_thickness < self.outer_radius and 0 < self.bottom_thickness < self.height):
            raise ValueError(f"impossible mug geometry: {self}")

    @property
    def inner_radius(self) -> float:
        return self.outer_radius - self.wall_thickness

    @property
    def inner_height(self) -> float:
        """Depth of the cavity [m]."""
        return self.height - self.bottom_thickness

    @property
    def capacity(self) -> float:
        """Cavity volume [m^3]."""
        return math.pi * self.inner_radius**2 * self.inner_height

    def mass_properties(self) -> tuple[float, tuple[float, float, float], float]:
        """(mass [kg], principal inertia about the centre of mass (Ixx, Iyy, Izz) [kg m^2], COM height [m]).

        Exact for the solid: outer cylinder minus the cavity cylinder.
        """
        rho, R, H = self.material_density, self.outer_radius, self.height
        r, t = self.inner_radius, self.bottom_thickness
        h = H - t
        m_o, m_i = rho * math.pi * R**2 * H, rho * math.pi * r**2 * h
        z_o, z_i = H / 2, t + h / 2
        m = m_o - m_i
        zc = (m_o * z_o - m_i * z_i) / m
        izz = 0.5 * (m_o * R**2 - m_i * r**2)
        ixx_o = m_o * (3 * R**2 + H**2) / 12 + m_o * (z_o - zc) ** 2
        ixx_i = m_i * (3 * r**2 + h**2) / 12 + m_i * (z_i - zc) ** 2
        ixx = ixx_o - ixx_i
        return m, (ixx, ixx, izz), zc


@dataclass(frozen=True, kw_only=True)
class BowlGeometry:
    """The target bowl: an open thin-walled cylinder on a solid cylindrical stand from the floor."""

    inner_radius: float = 0.10
    """[m] (the paper: 20 cm diameter)."""
    height: float = 0.10
    """Outer height of the bowl [m] (the paper: 10 cm)."""
    wall_thickness: float = 0.004
    rim_height: float = 0.40
    """Height of the rim above the floor [m] (the paper: 0.4 m elevation)."""
    stand_radius: float = 0.05
    """Radius of the solid stand under the bowl [m]."""

    @property
    def bottom_z(self) -> float:
        return self.rim_height - self.height


@dataclass(frozen=True, kw_only=True)
class BoxContainer:
    """An open-top box with thin walls standing on the floor, centred at (cx, cy): for validation scenes."""

    center_xy: tuple[float, float] = (0.0, 0.0)
    inner_size: tuple[float, float] = (0.1, 0.1)
    """Inner extent along x and y [m]."""
    height: float = 0.3


@dataclass(frozen=True, kw_only=True)
class FluidParams:
    """Position Based Fluids (Macklin & Müller 2013) parameters, normalised as in docs/physics.md."""

    rest_density: float = 1000.0
    """Density of the liquid [kg/m^3]; a particle's mass is rest_density * spacing^3."""
    kernel_ratio: float = 1.6
    """Smoothing length h / particle spacing d."""
    rest_density_scale: float = 1.02
    """rho0 as a multiple of the poly6 sum of an interior particle of a cubic lattice. The settled liquid
    is no lattice: at 1.0 its kernel sum reaches rho0 at 1.6-1.8 % fewer particles per volume (a still
    column stands that much taller than V/A, at 1 and 0.5 cm); 1.02 puts it within 0.05 %
    (`bench/hydrostatic.py`, docs/physics.md)."""
    iterations: int = 4
    """Constraint iterations per substep (density, and with them every contact of the world). Two
    hold a still column (hydrostatic test) but let a mug held by the drive-limited hand buzz and
    slide at lift-off (27 mm, 11 deg); four hold it (0.4 mm in a 3 s hold)."""
    relaxation: float = 0.01
    """CFM epsilon of Eq. 11 as a fraction of S0 = sum |grad C|^2 of an interior lattice particle."""
    scorr_k: float = 0.1
    """Artificial pressure strength (Eq. 13), as a fraction of 1/S0, at a substep of `scorr_dt`. It is
    applied once per substep (in the first constraint iteration) and scaled by (dt / scorr_dt)^2, as
    a force's displacement is: in every iteration it pushed the particles apart once per iteration,
    so more iterations or substeps added energy and slowed a free surface instead of converging."""
    scorr_dt: float = 1.0 / 960.0
    """Substep length [s] at which scorr_k holds unscaled (60 Hz control, 16 substeps)."""
    scorr_n: int = 4
    scorr_dq: float = 0.2
    """Delta q of Eq. 13 as a fraction of h."""
    xsph_c: float = 0.01
    """XSPH viscosity (Eq. 17)."""
    wall_viscosity: float = 0.01
    """XSPH viscosity against the static walls (floor, stand, bowl, box), whose virtual particles stand
    at rest: what slows water at a wall, where it has no Coulomb friction (particle_friction). Spilled
    liquid comes to rest on the floor instead of skating off. The mug's walls have none (their
    reaction would have to reach the mug)."""
    max_neighbours: int = 64
    """Capacity of each particle's neighbour list; overflow is counted per env, never silent."""

    def __post_init__(self) -> None:
        if not self.rest_density_scale > 0:
            raise ValueError(f"rest_density_scale must be > 0, got {self.rest_density_scale}")


@dataclass(frozen=True, kw_only=True)
class WorldConfig:
    """Everything that sizes and parameterises a batched world."""

    num_envs: int = 1
    max_particles: int = 0
    """Capacity of the particle arrays per env (fluid or proxy spheres)."""
    liquid: Liquid = Liquid.FLUID
    particle_spacing: float = 0.0073
    """Fluid particle spacing d [m] (the particle radius is d/2)."""
    proxy_radius: float = 0.01
    """Radius of a proxy sphere [m]."""
    proxy_friction: float = 0.1
    """Coulomb coefficient of proxy sphere contacts with each other and with the mug. The spheres do
    not spin, so their sliding friction stands in for rolling resistance: with the general 1.0 they
    stuck to a mug tipped past horizontal, as no liquid would. Against the floor, the stand and the
    bowl they keep static/dynamic_friction: spilled (or poured) liquid stays where it landed instead
    of skating off at the speed a flailing arm flung it."""
    proxy_iterations: int = 4
    """Constraint iterations per substep with proxy spheres. Two let the proxy pile rattle inside a
    mug held by the hand (the rattle shakes the grip: 10-13 mm of creep in a 3 s hold); four calm it."""
    ctrl_dt: float = 1.0 / 60.0
    """Control period [s]: one `step()`."""
    substeps: int = 16
    """Substeps per control period (Small Steps, Macklin et al. 2019)."""
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    static_friction: float = 1.0
    dynamic_friction: float = 0.8
    particle_friction: float = 0.0
    """Coulomb friction of fluid particles against walls and the mug (proxy spheres use their own).
    Water has none: at a wall it slips, and what slows it there is its viscosity (XSPH here), so
    the default is 0; a Coulomb term would also act with a strength that changes with the spacing."""
    mug: MugGeometry | None = field(default_factory=MugGeometry)
    bowl: BowlGeometry | None = None
    box: BoxContainer | None = None
    floor_tilt: float = 0.0
    """Initial tilt of every env's floor about the world y axis [rad]; World.set_floor_tilt() sets it per env."""
    fluid: FluidParams = field(default_factory=FluidParams)
    mug_contact_points: int = 24
    """Points per ring on the mug's bottom and top rims used for mug vs static contact."""
    world_half_extent: float = 10.0
    """The room's walls stand at |x|, |y| = this [m]: spilled liquid that slides that far stops there
    (counted, World.clamp_counts). An env is flagged as blown up when its mug leaves |x|, |y| < this, or
    anything leaves z in [-0.5, this]."""
    max_speed: float = 20.0
    """An env is flagged as blown up when a particle moves faster [m/s] (checked every substep)."""
    broad_phase_speed: float = 20.0
    """[m/s] What the once-per-substep broad phases allow a body to move within a substep (their margin
    is this x h plus a contact's reach); its own setting, not a health bound."""
    reach_height: float = 2.0
    """[m] The highest anything can lift the mug to: the mug's health bound allows a fall from there."""
    health_margin: float = 1.5
    """The mug's health bound is this times the fastest a push and a fall can make it move (World)."""
    particle_speed_cap: float = 0.0
    """Clamp particle speeds to this [m/s] (0: one particle radius per substep; prevents tunnelling)."""
    max_depenetration_speed: float = 1.0
    """[m/s] The fastest a static shape (floor, stand, bowl) pushes the mug out of an overlap: over a
    substep the mug's points separate from the shape by at most this x h beyond undoing their approach,
    so a deep overlap resolves over substeps instead of throwing the mug (counted, World.clamp_counts)."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.max_particles < 0:
            raise ValueError("max_particles must be >= 0")
        if self.substeps < 1 or self.ctrl_dt <= 0:
            raise ValueError("ctrl_dt must be > 0 and substeps >= 1")
        if not 0 <= self.dynamic_friction <= self.static_friction:
            raise ValueError("need 0 <= dynamic_friction <= static_friction")
        if self.max_depenetration_speed <= 0:
            raise ValueError(f"max_depenetration_speed must be > 0, got {self.max_depenetration_speed}")

    @property
    def dt(self) -> float:
        """Substep length h [s]."""
        return self.ctrl_dt / self.substeps

    @property
    def particle_radius(self) -> float:
        """Contact radius of a particle of the configured liquid [m]."""
        return self.particle_spacing / 2 if self.liquid == Liquid.FLUID else self.proxy_radius

    @property
    def kernel_radius(self) -> float:
        """SPH smoothing length h [m]."""
        return self.fluid.kernel_ratio * self.particle_spacing

    @property
    def speed_cap(self) -> float:
        if self.particle_speed_cap > 0:
            return self.particle_speed_cap
        return self.particle_radius / self.dt


LOOPS = ("auto", "envs", "stages")
"""CouplerConfig.loops' values."""


def per_env_loops(loops: str) -> bool:
    """Whether a `loops` setting ("auto", "envs", "stages") runs the stages env by env on the running
    Taichi backend ("auto": on the CPU)."""
    if loops == "auto":
        import taichi as ti

        return ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)
    return loops == "envs"


@dataclass(frozen=True)
class CouplerConfig:
    """Contacts of the driven collision spheres (the robot's) with the mug and the particles."""

    max_depenetration_speed: float = 1.0
    """Cap on how fast a sphere's overlap with the mug, a static shape or a particle is resolved [m/s] (as
    PhysX's maxDepenetrationVelocity): over a substep the pair separates by at most this times h beyond
    undoing its approach, whatever the iterations."""
    friction_anchor_margin: float = 1e-3
    """A sphere keeps its static-friction anchor on the mug while within this gap [m] of the wall (a
    contact that the last correction just pushed apart still sticks)."""
    shock_propagation: bool = True
    """A mug held by a static shape (normal n_f) gives way to a sphere's push (normal n) only in the
    support's plane: pinned within the support's friction cone, else mobility w (1 - (n . n_f)^2);
    the supports take the rest of the reaction, so a pinned mug stops the sphere."""
    mass_matrix_substeps: int = 16
    """Substeps between evaluations of the robot's mass matrix M(q) and the factors of its implicit
    systems (16: once per control step); in between, an env is factored again only where a drive's
    effort limit or a stop's lock starts or stops binding. 1: every substep."""

    loops: str = "auto"
    """How the coupled step's stages loop: "envs", one parallel loop over the envs per substep, each env's
    stages in turn (with PBF, around the liquid's own stages; a CPU's round trip through its thread pool,
    tens of microseconds, costs more than most stages' work); "stages", each stage a parallel loop over
    envs x items (a GPU's layout: thousands of threads); "auto", envs on the CPU. Both give the same
    numbers (bitwise on the CPU, which builds without fast math)."""

    def __post_init__(self) -> None:
        if self.loops not in LOOPS:
            raise ValueError(f"loops must be one of {', '.join(LOOPS)}, got {self.loops!r}")
        if self.max_depenetration_speed <= 0 or self.friction_anchor_margin < 0:
            raise ValueError("need max_depenetration_speed > 0 and friction_anchor_margin >= 0")
        if self.mass_matrix_substeps < 1:
            raise ValueError(f"mass_matrix_substeps must be >= 1, got {self.mass_matrix_substeps}")
