"""A cloth as a mass-spring grid: structural, shear and bending springs, gravity, table contact.

The cloth is an ``nx x ny`` grid of equal particles ``x_i`` [m], laid out flat on the table
at reset (grid index ``(i, j)`` -> world ``x`` grows with ``i``, ``y`` with ``j``). Springs
join grid neighbours at distance 1 (structural), the diagonals (shear) and neighbours at
distance 2 (bending); each keeps its rest length ``L0``.

One step of ``dt`` [s] runs ``substeps`` position-based substeps of ``h = dt / substeps``:
``v <- (1 - c h) (v + g h)``, predicted ``p = x + v h``; then ``iterations`` Jacobi sweeps
project every spring ``(a, b)`` towards its rest length,
``dp_a = k w_a / (w_a + w_b) (|d| - L0) d / |d|`` with ``d = p_b - p_a`` and inverse masses
``w`` (0 for a grasped particle), averaged over the springs of each particle; contact keeps
``p_z >= z_table + r`` and a particle lying over another layer of the cloth (closer than
``0.75`` grid spacings horizontally, more than two grid steps apart) at least ``r`` above it;
particles in contact with the table keep only ``1 - mu`` of their horizontal motion
(friction). Finally ``v = (p - x) / h``, ``x = p``. Position-based projection is stable at
any step; the stiffness ``k`` per sweep sets how stiff each kind of spring is.

A grasped particle follows its gripper: ``x_i = q_j + r_i`` (``r_i`` fixed at the grasp),
interpolated linearly across the substeps. The cloth sleeps (is not simulated) while nothing
holds it and it is at rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

import numpy as np

from goc_framework.errors import ConfigError
from goc_framework.model.scene import vector

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity [m/s^2]."""
STIFFNESS = {"structural": 1.0, "shear": 0.6, "bending": 0.02}
"""Spring kind -> stiffness ``k`` per Jacobi sweep (1 = fully projected)."""
COMPRESSION = 0.1
"""Share of the stiffness that resists compression (a cloth buckles rather than push)."""
REST_SPEED = 2e-3
"""A free cloth whose particles are all slower than this sleeps [m/s]."""
LAYER_REACH = 0.75
"""Horizontal distance, in grid spacings, within which a particle rests on another layer."""
PINCH_REACH = 1.2
"""Distance, in grid spacings, within which a gripper pinches the layers under its particle."""


@dataclass
class ClothSpec:
    """One ``scene.objects`` entry of ``kind: cloth``.

    Attributes:
        name: Object name.
        size: ``(sx, sy)`` side lengths [m].
        resolution: ``(nx, ny)`` particles per side (at least 3 each).
        position: ``(2,)`` nominal centre ``x, y`` [m].
        jitter: Half-width of the uniform ``x``/``y`` jitter of the centre [m].
        thickness: Contact radius ``r`` of a particle (half the cloth's thickness) [m].
        damping: ``c``: velocity damping rate [1/s].
        friction: ``mu``: share of horizontal motion lost per substep in table contact.
    """

    name: str
    size: np.ndarray
    resolution: tuple[int, int]
    position: np.ndarray
    jitter: float = 0.0
    thickness: float = 0.002
    damping: float = 2.0
    friction: float = 0.8


CLOTH_KEYS = {
    "kind",
    "size",
    "resolution",
    "position",
    "jitter",
    "thickness",
    "damping",
    "friction",
}


def _non_negative(where: str, key: str, value: Any, upper: float | None = None) -> float:
    """A finite number ``>= 0`` (and ``<= upper``); a ConfigError names ``where.key``."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and np.isfinite(float(value))
    if not ok or value < 0 or (upper is not None and value > upper):
        bound = f"in [0, {upper:g}]" if upper is not None else ">= 0"
        raise ConfigError(f"{where}.{key} must be a number {bound}, got {value!r}")
    return float(value)


def parse_cloth(name: str, entry: Mapping[str, Any]) -> ClothSpec:
    """Validate a ``kind: cloth`` entry of ``scene.objects``.

    Args:
        name: Object name.
        entry: ``{kind: cloth, size: s | [sx, sy] [m], resolution: n | [nx, ny],
            position: [x, y] | [x, y, z] [m], [jitter], [thickness], [damping], [friction]}``.

    Returns:
        The parsed cloth.

    Raises:
        ConfigError: An unknown key, a missing ``position`` or a bad value.
    """
    where = f"scene.objects.{name}"
    unknown = set(entry) - CLOTH_KEYS
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)}; valid for a cloth: {sorted(CLOTH_KEYS)}"
        )
    size = entry.get("size", 0.3)
    size = [size, size] if isinstance(size, Real) else size
    dims = vector(size, 2, f"{where}.size")
    if np.any(dims <= 0):
        raise ConfigError(f"{where}.size must be positive, got {size!r}")
    res = entry.get("resolution", 9)
    res = [res, res] if isinstance(res, Real) else res
    if (
        not isinstance(res, Sequence)
        or len(res) != 2
        or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 3 for n in res)
    ):
        raise ConfigError(f"{where}.resolution must be an integer >= 3 or [nx, ny], got {res!r}")
    if "position" not in entry:
        raise ConfigError(f"{where}: missing 'position' ([x, y] [m])")
    raw = entry["position"]
    if isinstance(raw, Sequence) and not isinstance(raw, str) and len(raw) == 3:
        raw = raw[:2]  # the cloth lies on the table
    return ClothSpec(
        name=name,
        size=dims,
        resolution=(int(res[0]), int(res[1])),
        position=vector(raw, 2, f"{where}.position"),
        jitter=_non_negative(where, "jitter", entry.get("jitter", 0.0)),
        thickness=_non_negative(where, "thickness", entry.get("thickness", 0.002)),
        damping=_non_negative(where, "damping", entry.get("damping", 2.0)),
        friction=_non_negative(where, "friction", entry.get("friction", 0.8), upper=1.0),
    )


Pair = tuple[tuple[slice, slice], tuple[slice, slice]]
"""A spring set on the ``(nx, ny)`` grid: the slices of its first and of its second ends."""


def grid_springs(nx: int, ny: int) -> dict[str, list[Pair]]:
    """Every spring of an ``nx x ny`` grid, in sets of grid slices, per kind.

    In a structural or shear set no two springs share a particle (a Gauss-Seidel sweep
    projects set after set); a bending set holds every bending spring of one direction.
    """
    every = slice(None)
    out: dict[str, list[Pair]] = {"structural": [], "shear": [], "bending": []}
    for c in (0, 1):
        out["structural"] += [
            ((slice(c, nx - 1, 2), every), (slice(c + 1, nx, 2), every)),
            ((every, slice(c, ny - 1, 2)), (every, slice(c + 1, ny, 2))),
        ]
        out["shear"] += [
            ((slice(c, nx - 1, 2), slice(0, ny - 1)), (slice(c + 1, nx, 2), slice(1, ny))),
            ((slice(c + 1, nx, 2), slice(0, ny - 1)), (slice(c, nx - 1, 2), slice(1, ny))),
        ]
    out["bending"] = [
        ((slice(0, nx - 2), every), (slice(2, nx), every)),
        ((every, slice(0, ny - 2)), (every, slice(2, ny))),
    ]
    return out


def spring_pairs(nx: int, ny: int) -> np.ndarray:
    """Particle index pairs ``(S, 2)`` of every spring (index ``i ny + j``), kind by kind."""
    idx = np.arange(nx * ny).reshape(nx, ny)
    kinds = grid_springs(nx, ny)
    pairs = [
        np.stack([idx[a].ravel(), idx[b].ravel()], axis=1)
        for sets in kinds.values()
        for a, b in sets
    ]
    return np.concatenate(pairs)


@dataclass
class Cloth:
    """The state of one cloth (see the module docstring).

    Attributes:
        spec: The parsed scene entry.
        x: ``(N, 3)`` particle positions [m], ``N = nx ny``.
        v: ``(N, 3)`` particle velocities [m/s].
        table_height: Height of the table surface [m].
        pins: Grasped particle -> ``(agent, offset r_i [m])``.
        asleep: Whether the cloth is at rest and not simulated.
    """

    spec: ClothSpec
    x: np.ndarray
    v: np.ndarray
    table_height: float
    pins: dict[int, tuple[int, np.ndarray]] = field(default_factory=dict)
    asleep: bool = False

    def __post_init__(self) -> None:
        nx, ny = self.spec.resolution
        grid = self.x.reshape(nx, ny, 3)
        self.sets = [
            (a, b, STIFFNESS[kind], np.linalg.norm(grid[b] - grid[a], axis=2))
            for kind, sets in grid_springs(nx, ny).items()
            for a, b in sets
        ]
        self.springs = spring_pairs(nx, ny)
        self.rest = np.linalg.norm(self.x[self.springs[:, 1]] - self.x[self.springs[:, 0]], axis=1)
        self.rest_xy = self.x[:, :2].copy()
        self.spacing = float(np.min(self.spec.size / (np.array(self.spec.resolution) - 1)))
        cells = np.stack(np.unravel_index(np.arange(nx * ny), (nx, ny)), axis=1)
        steps = np.abs(cells[:, None, :] - cells[None, :, :]).max(axis=2)
        self.far = steps > 2  # pairs that may lie on top of each other (other layers)

    def stretch(self) -> np.ndarray:
        """``|x_b - x_a| / L0`` of every spring (order of :attr:`springs`)."""
        a, b = self.springs.T
        return np.linalg.norm(self.x[b] - self.x[a], axis=1) / self.rest

    @property
    def centre(self) -> np.ndarray:
        """Mean particle position [m]."""
        return self.x.mean(axis=0)

    def index(self, i: int, j: int) -> int:
        """Particle index of grid point ``(i, j)``."""
        return i * self.spec.resolution[1] + j

    def corner(self, sx: int, sy: int) -> int:
        """Particle index of the corner in the grid direction ``(sx, sy)``, entries ``+-1``."""
        nx, ny = self.spec.resolution
        return self.index(0 if sx < 0 else nx - 1, 0 if sy < 0 else ny - 1)

    def held_by(self, j: int) -> list[int]:
        """Particles agent ``j`` holds."""
        return [i for i, (agent, _) in self.pins.items() if agent == j]

    def nearest(self, pos: np.ndarray) -> tuple[int, float]:
        """The free particle nearest to ``pos`` [m] and its distance [m] (``inf``: none free)."""
        dist = np.linalg.norm(self.x - pos, axis=1)
        if self.pins:
            dist[list(self.pins)] = np.inf
        i = int(np.argmin(dist))
        return i, float(dist[i])

    def pinch(self, j: int, pos: np.ndarray) -> list[int]:
        """Pin the free particle nearest to ``pos`` [m] and the layers under or over it.

        With it goes the nearest free particle of every other layer within ``PINCH_REACH``
        spacings (a particle of another layer is more than two grid steps from the others),
        all to gripper ``j``.

        Returns:
            The pinned particles.
        """
        i, _ = self.nearest(pos)
        dist = np.linalg.norm(self.x - self.x[i], axis=1)
        picked = [i]
        for k in np.argsort(dist):  # nearest first: one particle per other layer
            k = int(k)
            if dist[k] > PINCH_REACH * self.spacing:
                break
            if k not in self.pins and all(self.far[k, p] for p in picked):
                picked.append(k)
        for k in picked:
            self.pins[k] = (j, self.x[k] - pos)
        self.asleep = False
        return picked

    def release(self, j: int) -> list[int]:
        """Free the particles gripper ``j`` holds (they fall from the next step on)."""
        freed = self.held_by(j)
        for i in freed:
            del self.pins[i]
        if freed:
            self.asleep = False
        return freed

    def step(self, dt: float, q0: np.ndarray, q1: np.ndarray, substeps: int, sweeps: int) -> None:
        """Advance by ``dt`` [s] while the grippers move from ``q0`` to ``q1`` (``(M, >=3)``)."""
        if self.asleep and not self.pins:
            return
        h = dt / substeps
        pinned = np.array(sorted(self.pins), dtype=int)
        w = np.ones(len(self.x))
        w[pinned] = 0.0
        coeffs = self._coefficients(w)
        tether = self.rest_xy[:, None, :] - self.rest_xy[None, pinned, :]
        tethers = np.sqrt((tether**2).sum(axis=2))  # (N, P) geodesic rest distances
        for s in range(1, substeps + 1):
            alpha = s / substeps
            targets = self._pin_targets(pinned, (1 - alpha) * q0 + alpha * q1)
            self._substep(h, w, pinned, targets, sweeps, coeffs, tethers)
        self.asleep = not self.pins and float(np.abs(self.v).max()) < REST_SPEED

    def relax(self, dt: float, substeps: int, sweeps: int, max_time: float) -> float:
        """Simulate the free cloth until it sleeps or ``max_time`` [s] passes; the time taken."""
        t, q = 0.0, np.zeros((0, 3))
        while not self.asleep and t < max_time:
            self.step(dt, q, q, substeps, sweeps)
            t += dt
        return t

    def at_rest(self) -> bool:
        """Whether nothing holds the cloth and it does not move."""
        return not self.pins and float(np.abs(self.v).max()) < REST_SPEED

    def _pin_targets(self, pinned: np.ndarray, q: np.ndarray) -> np.ndarray:
        if not len(pinned):
            return np.zeros((0, 3))
        return np.array([q[self.pins[i][0], :3] + self.pins[i][1] for i in pinned])

    def _coefficients(self, w: np.ndarray) -> list[tuple[Any, ...]]:
        """Per spring set: its slices, ``L0`` and ``k w_a / (w_a + w_b)``, ``k w_b / (...)``."""
        nx, ny = self.spec.resolution
        grid = w.reshape(nx, ny)
        out = []
        for a, b, k, rest in self.sets:
            total = np.maximum(grid[a] + grid[b], 1e-12)
            out.append(
                (a, b, rest, (k * grid[a] / total)[..., None], (k * grid[b] / total)[..., None])
            )
        return out

    def _substep(
        self,
        h: float,
        w: np.ndarray,
        pinned: np.ndarray,
        targets: np.ndarray,
        sweeps: int,
        coeffs: list[tuple[Any, ...]],
        tethers: np.ndarray,
    ) -> None:
        spec = self.spec
        self.v = (1.0 - spec.damping * h) * (self.v + GRAVITY * h)
        p = self.x + self.v * h
        p[pinned] = targets
        floor = self.table_height + spec.thickness
        depth = np.maximum(floor - p[:, 2], 0.0)  # how far gravity pushed into the table
        for _ in range(sweeps):
            _project(p.reshape(*self.spec.resolution, 3), coeffs)
            if len(pinned):
                _tether(p, targets, tethers, w)
            np.maximum(p[:, 2], floor, out=p[:, 2])
            p[pinned] = targets
        depth += self._layer(p, w)
        contact = ((p[:, 2] <= floor + 1e-6) | (depth > 0)) & (w > 0)
        _friction(p, self.x, spec.friction * depth, contact)
        self.v = (p - self.x) / h
        self.x = p

    def _layer(self, p: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Lift particles that lie over another layer of the cloth to ``2 r`` above it.

        Who lies over whom is decided by the heights before the substep (ties: by index).

        Returns:
            How far each particle was lifted [m] (its contact depth, for friction).
        """
        gap = 2.0 * self.spec.thickness
        dxy = p[:, None, :2] - p[None, :, :2]
        near = (np.einsum("abk,abk->ab", dxy, dxy) < (LAYER_REACH * self.spacing) ** 2) & self.far
        was = self.x[:, 2][:, None] - self.x[:, 2][None, :]  # z_a - z_b before the substep
        order = np.arange(len(p))
        above = (was > 1e-9) | ((np.abs(was) <= 1e-9) & (order[:, None] > order[None, :]))
        below = near & above & (p[:, 2][:, None] - p[:, 2][None, :] < gap)
        lifted = np.zeros(len(p))
        if not below.any():
            return lifted
        support = np.where(below, p[:, 2][None, :] + gap, -np.inf).max(axis=1)
        lift = (support > p[:, 2]) & (w > 0)
        lifted[lift] = support[lift] - p[lift, 2]
        p[lift, 2] = support[lift]
        return lifted


def place_cloth(spec: ClothSpec, rng: np.random.Generator, table_height: float) -> Cloth:
    """A flat cloth on the table at its jittered centre.

    Args:
        spec: The parsed scene entry.
        rng: Seeded generator for the jitter.
        table_height: Height of the table surface [m].
    """
    centre = spec.position + rng.uniform(-spec.jitter, spec.jitter, 2)
    nx, ny = spec.resolution
    gx = np.linspace(-spec.size[0] / 2, spec.size[0] / 2, nx)
    gy = np.linspace(-spec.size[1] / 2, spec.size[1] / 2, ny)
    xx, yy = np.meshgrid(gx, gy, indexing="ij")
    x = np.stack([xx.ravel() + centre[0], yy.ravel() + centre[1], np.full(nx * ny, 0.0)], axis=1)
    x[:, 2] = table_height + spec.thickness
    return Cloth(spec, x, np.zeros_like(x), table_height, asleep=True)


def _project(grid: np.ndarray, coeffs: list[tuple[Any, ...]]) -> None:
    """One sweep over the spring sets of the ``(nx, ny, 3)`` grid (module docstring), in place."""
    for a, b, rest, ca, cb in coeffs:
        pa, pb = grid[a], grid[b]
        d = pb - pa
        length = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
        excess = length - rest
        excess[excess < 0] *= COMPRESSION
        d *= (excess / np.maximum(length, 1e-12))[..., None]
        pa += ca * d
        pb -= cb * d


def _tether(p: np.ndarray, anchors: np.ndarray, tethers: np.ndarray, w: np.ndarray) -> None:
    """Keep every free particle within its rest distance of every grasped one, in place.

    ``|p_i - p_g| <= |X_i - X_g|`` (``X``: the flat layout): a cloth does not stretch away
    from where it is held (long-range attachments).
    """
    d = p[:, None, :] - anchors[None, :, :]
    dist = np.sqrt((d * d).sum(axis=2))
    excess = np.maximum(dist - tethers, 0.0) / np.maximum(dist, 1e-12)
    worst = np.argmax(excess, axis=1)
    rows = np.arange(len(p))
    p -= (w * excess[rows, worst])[:, None] * d[rows, worst]


def _friction(p: np.ndarray, x: np.ndarray, limit: np.ndarray, contact: np.ndarray) -> None:
    """Coulomb friction of the particles in contact (table or another layer), in place.

    A particle in contact keeps its horizontal displacement ``dx = p_xy - x_xy`` only
    beyond ``limit = mu d`` [m] (``d``: how far the substep pushed it into its support): it
    sticks when ``|dx| <= mu d`` and slides by ``|dx| - mu d`` otherwise.
    """
    if not contact.any():
        return
    dx = p[contact, :2] - x[contact, :2]
    norm = np.sqrt((dx * dx).sum(axis=1))
    keep = np.maximum(norm - limit[contact], 0.0) / np.maximum(norm, 1e-12)
    p[contact, :2] = x[contact, :2] + keep[:, None] * dx
