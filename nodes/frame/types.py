"""Port types of the frame domain (pure data): ``Frame``, a welded steel-bar frame (FrameForm),
with small test frames; ``OptHistory``; the FrameForm I pipeline values ``FrameStripes``,
``Decomposition``, ``UnitParameterization`` and ``FabSequence``. Their file codecs and
pictures are in :mod:`.codecs`.

A frame is a set of nodes joined by bars. Bars are of two kinds:

- kind 0, *continuous-bar segments*: each continuous bar is an ordered node chain
  (``chains[c]``), and every pair of consecutive chain nodes is one kind-0 bar;
- kind 1, *straight bars*: short bars inserted and welded between neighbouring continuous bars.

Joints are welded (rigid): forces and moments pass through them (6 DOF per node).

Units are SI: metres, m², newtons, pascals, kg/m³.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fabflow.engine.types import PortType
from fabflow.nodes.field.types import DirectionField, StripePattern
from fabflow.nodes.types import Mesh, Patch

__all__ = [
    "Frame",
    "CONTINUOUS",
    "STRAIGHT",
    "DEFAULT_DIAMETER",
    "default_material",
    "circle_area",
    "cantilever",
    "l_frame",
    "portal",
    "grid_frame",
    "stool_unit",
    "OptHistory",
    "FrameStripes",
    "Decomposition",
    "UnitParameterization",
    "segment_vertices",
    "FabSequence",
]

CONTINUOUS = 0
STRAIGHT = 1
DEFAULT_DIAMETER = 4.5e-3  # B500A rebar


def default_material(E: float = 210e9, nu: float = 0.3, G: float | None = None,
                     sigma_yield: float = 500e6, density: float = 7850.0) -> dict:
    """Steel defaults; ``G = E / (2 (1 + nu))`` unless given (the thesis's 150 GPa is not used)."""
    return {"E": float(E), "nu": float(nu),
            "G": float(E / (2.0 * (1.0 + nu)) if G is None else G),
            "sigma_yield": float(sigma_yield), "density": float(density)}


def circle_area(diameter) -> np.ndarray:
    return np.pi * np.asarray(diameter, dtype=float) ** 2 / 4.0


#: attrs keys holding the node pairs of removed bars (drawn grey in pictures and the editor)
REMOVED_BAR_KEYS = ("removed_bars", "topology_removed_bars", "pruned_bars", "letter_removed_bars")


@dataclasses.dataclass(frozen=True, eq=False)
class Frame(PortType):
    """A welded bar frame.

    nodes: (k, 3) float, metres
    bars: (b, 2) int, node pairs
    bar_kind: (b,) int, 0 = continuous-bar segment, 1 = straight bar
    chains: list of int arrays, each continuous bar as an ordered node chain; its consecutive
        node pairs are exactly the kind-0 bars (in either orientation)
    diameter: (b,) metres (used for crossings, tubes, outer-fibre stress)
    area: (b,) m² (the analysed cross-section; the optimizer's design variable for straight bars)
    supports: (k,) bool (all 6 DOF fixed) or (k, 6) bool per DOF (ux, uy, uz, rx, ry, rz)
    unit: (k,) int, the fabricable unit each node belongs to
    loads: optional (k, 6) nodal forces (N) and moments (N·m)
    material: dict with E, nu, G, sigma_yield, density (see :func:`default_material`)
    attrs: free per-frame data. Conventions: ``attrs["bar_values"]`` (b,) a scalar per bar to
        colour by (e.g. stress ratio), ``attrs["bar_values_name"]`` its name,
        ``attrs["violations"]`` bar indices to highlight, ``attrs["removed_bars"]`` (r, 2) node
        pairs of bars removed by the optimizer (drawn grey; also ``topology_removed_bars``
        from frame.topology and ``pruned_bars`` from frame.prune: :meth:`removed_bar_pairs`).

    Construct with :meth:`from_chains` unless you already have all per-bar arrays.
    """

    nodes: np.ndarray
    bars: np.ndarray
    bar_kind: np.ndarray
    chains: list
    diameter: np.ndarray
    area: np.ndarray
    supports: np.ndarray
    unit: np.ndarray
    loads: np.ndarray | None = None
    material: dict = dataclasses.field(default_factory=default_material)
    attrs: dict = dataclasses.field(default_factory=dict)
    name: str = ""


    def __post_init__(self) -> None:
        P = np.asarray(self.nodes, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"frame nodes must have shape (k, 3), got {P.shape}")
        k = P.shape[0]
        B = np.asarray(self.bars, dtype=np.int64)
        if B.size == 0:
            B = B.reshape(0, 2)
        if B.ndim != 2 or B.shape[1] != 2:
            raise ValueError(f"frame bars must have shape (b, 2), got {B.shape}")
        b = B.shape[0]
        if b and (B.min() < 0 or B.max() >= k):
            raise ValueError(f"frame bars refer to node ids outside 0..{k - 1}")
        if b and np.any(B[:, 0] == B[:, 1]):
            i = int(np.flatnonzero(B[:, 0] == B[:, 1])[0])
            raise ValueError(f"bar {i} joins node {B[i, 0]} to itself")

        def per_bar(v, name, dtype, default):
            a = np.full(b, default, dtype=dtype) if v is None else np.asarray(v, dtype=dtype)
            if a.ndim == 0:
                a = np.full(b, a, dtype=dtype)
            if a.shape != (b,):
                raise ValueError(f"frame {name} must have shape ({b},), got {a.shape}")
            return a

        kind = per_bar(self.bar_kind, "bar_kind", np.int64, STRAIGHT)
        if b and not np.isin(kind, (CONTINUOUS, STRAIGHT)).all():
            raise ValueError("frame bar_kind must be 0 (continuous segment) or 1 (straight)")
        diam = per_bar(self.diameter, "diameter", np.float64, DEFAULT_DIAMETER)
        area = per_bar(circle_area(diam) if self.area is None else self.area, "area",
                       np.float64, 0.0)
        S = np.zeros(k, dtype=bool) if self.supports is None else np.asarray(self.supports,
                                                                              dtype=bool)
        if S.shape not in ((k,), (k, 6)):
            raise ValueError(f"frame supports must have shape ({k},) or ({k}, 6), got {S.shape}")
        U = np.zeros(k, np.int64) if self.unit is None else np.asarray(self.unit, np.int64)
        if U.ndim == 0:
            U = np.full(k, U, dtype=np.int64)
        if U.shape != (k,):
            raise ValueError(f"frame unit must have shape ({k},), got {U.shape}")
        L = None
        if self.loads is not None:
            L = np.asarray(self.loads, dtype=np.float64)
            if L.shape == (k, 3):
                L = np.hstack([L, np.zeros((k, 3))])
            if L.shape != (k, 6):
                raise ValueError(f"frame loads must have shape ({k}, 6) or ({k}, 3), "
                                 f"got {L.shape}")
        chains = [np.asarray(c, dtype=np.int64).reshape(-1) for c in (self.chains or [])]
        for ci, c in enumerate(chains):
            if c.size and (c.min() < 0 or c.max() >= k):
                raise ValueError(f"chain {ci} refers to node ids outside 0..{k - 1}")
        mat = default_material()
        mat.update(self.material or {})
        if self.material and "G" not in self.material:
            mat["G"] = mat["E"] / (2.0 * (1.0 + mat["nu"]))
        for name, val in (("nodes", P), ("bars", B), ("bar_kind", kind), ("chains", chains),
                          ("diameter", diam), ("area", area), ("supports", S), ("unit", U),
                          ("loads", L), ("material", mat), ("attrs", dict(self.attrs or {}))):
            object.__setattr__(self, name, val)

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_chains(cls, nodes, chains, straight=(), *, diameter=DEFAULT_DIAMETER,
                    straight_diameter=None, supports=None, unit=None, loads=None,
                    material=None, attrs=None, name="") -> Frame:
        """Build a frame from continuous-bar chains and straight-bar node pairs.

        Bars are ordered: all chain segments first (chain by chain, in chain order), then the
        straight bars. ``diameter`` applies to continuous bars, ``straight_diameter`` (default
        the same) to straight bars; areas are the circle areas.
        """
        chains = [np.asarray(c, dtype=np.int64).reshape(-1) for c in chains]
        seg = [np.stack([c[:-1], c[1:]], axis=1) for c in chains if c.size > 1]
        seg = np.concatenate(seg) if seg else np.zeros((0, 2), np.int64)
        st = np.asarray(straight, dtype=np.int64).reshape(-1, 2)
        bars = np.concatenate([seg, st])
        kind = np.r_[np.zeros(len(seg), np.int64), np.ones(len(st), np.int64)]
        sd = diameter if straight_diameter is None else straight_diameter
        diam = np.r_[np.full(len(seg), float(diameter)), np.full(len(st), float(sd))]
        k = len(np.asarray(nodes))
        return cls(nodes=nodes, bars=bars, bar_kind=kind, chains=chains, diameter=diam,
                   area=circle_area(diam), supports=supports if supports is not None
                   else np.zeros(k, bool), unit=unit if unit is not None else np.zeros(k, int),
                   loads=loads, material=material or default_material(), attrs=attrs or {},
                   name=name)

    def replace(self, **changes) -> Frame:
        """A copy with some fields changed (arrays are copied, so the result is writable)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields.update(changes)
        for key, v in list(fields.items()):
            if isinstance(v, np.ndarray):
                fields[key] = v.copy()
        fields["chains"] = [np.array(c) for c in fields["chains"]]
        fields["attrs"] = dict(fields["attrs"])
        fields["material"] = dict(fields["material"])
        return Frame(**fields)

    # -- views -------------------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_bars(self) -> int:
        return int(self.bars.shape[0])

    @property
    def straight(self) -> np.ndarray:
        """Boolean mask of straight bars (kind 1)."""
        return self.bar_kind == STRAIGHT

    @property
    def continuous(self) -> np.ndarray:
        """Boolean mask of continuous-bar segments (kind 0)."""
        return self.bar_kind == CONTINUOUS

    @property
    def support_mask(self) -> np.ndarray:
        """(k, 6) bool: fixed DOFs per node."""
        S = np.asarray(self.supports, dtype=bool)
        return np.repeat(S[:, None], 6, axis=1) if S.ndim == 1 else S

    @property
    def load_vector(self) -> np.ndarray:
        """(k, 6) nodal loads (zeros when none were given)."""
        return np.zeros((self.n_nodes, 6)) if self.loads is None else np.asarray(self.loads)

    def lengths(self, nodes: np.ndarray | None = None) -> np.ndarray:
        P = self.nodes if nodes is None else nodes
        d = P[self.bars[:, 1]] - P[self.bars[:, 0]]
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    def weight(self) -> float:
        """Mass in kg (Σ l·a·density)."""
        return float(np.sum(self.lengths() * self.area) * self.material["density"])

    def chain_of_node(self) -> np.ndarray:
        """(k,) index of the chain each node lies on (-1 if none; first chain wins)."""
        out = np.full(self.n_nodes, -1, np.int64)
        for ci in range(len(self.chains) - 1, -1, -1):
            out[self.chains[ci]] = ci
        return out

    def validate(self) -> list[str]:
        """Consistency problems between chains and kind-0 bars (empty list when consistent)."""
        problems = []
        seg = set()
        for ci, c in enumerate(self.chains):
            if len(c) < 2:
                problems.append(f"chain {ci} has fewer than two nodes")
            for a, b in zip(c[:-1], c[1:], strict=True):
                seg.add((min(a, b), max(a, b)))
        k0 = {(min(a, b), max(a, b)) for (a, b), kd in zip(self.bars, self.bar_kind,
                                                           strict=True) if kd == CONTINUOUS}
        for a, b in sorted(seg - k0):
            problems.append(f"chain segment {a}-{b} has no kind-0 bar")
        for a, b in sorted(k0 - seg):
            problems.append(f"kind-0 bar {a}-{b} is not a segment of any chain")
        return problems

    # -- files -------------------------------------------------------------------------------
    def to_json(self) -> dict:
        def j(v):
            if isinstance(v, np.ndarray):
                return v.tolist()
            if isinstance(v, dict):
                return {str(a): j(b) for a, b in v.items()}
            if isinstance(v, (list, tuple)):
                return [j(x) for x in v]
            if isinstance(v, np.generic):
                return v.item()
            return v

        return {"type": "Frame", "version": 1, "name": self.name,
                "nodes": j(self.nodes), "bars": j(self.bars), "bar_kind": j(self.bar_kind),
                "chains": [j(c) for c in self.chains], "diameter": j(self.diameter),
                "area": j(self.area), "supports": j(self.supports), "unit": j(self.unit),
                "loads": None if self.loads is None else j(self.loads),
                "material": j(self.material), "attrs": j(self.attrs)}

    @classmethod
    def from_json(cls, d: dict) -> Frame:
        return cls(nodes=np.asarray(d["nodes"], float).reshape(-1, 3),
                   bars=np.asarray(d["bars"], np.int64).reshape(-1, 2),
                   bar_kind=np.asarray(d["bar_kind"], np.int64),
                   chains=[np.asarray(c, np.int64) for c in d.get("chains", [])],
                   diameter=np.asarray(d["diameter"], float), area=np.asarray(d["area"], float),
                   supports=np.asarray(d["supports"], bool), unit=np.asarray(d["unit"], np.int64),
                   loads=None if d.get("loads") is None else np.asarray(d["loads"], float),
                   material=d.get("material") or default_material(), attrs=d.get("attrs") or {},
                   name=d.get("name", ""))

    def removed_bar_pairs(self) -> np.ndarray:
        """(r, 2) node pairs of every bar the optimizer, frame.topology and frame.prune took
        out (attrs ``removed_bars``, ``topology_removed_bars``, ``pruned_bars``,
        ``letter_removed_bars``), each once; pairs naming no node of this frame are dropped."""
        pairs = [np.asarray(self.attrs.get(k, []), dtype=np.int64).reshape(-1, 2)
                 for k in REMOVED_BAR_KEYS]
        P = np.sort(np.concatenate(pairs), axis=1)
        P = P[(P >= 0).all(axis=1) & (P < self.n_nodes).all(axis=1)]
        return np.unique(P, axis=0) if len(P) else P

    def bar_values(self) -> tuple[np.ndarray, str]:
        """The per-bar scalar pictures are coloured by: ``attrs['bar_values']`` or the kind."""
        v = self.attrs.get("bar_values")
        if v is not None and np.asarray(v).shape == (self.n_bars,):
            return np.asarray(v, float), str(self.attrs.get("bar_values_name", "value"))
        return self.bar_kind.astype(float), "kind"

    def tube_mesh(self, sides: int = 8, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray,
                                                                        np.ndarray]:
        """Cylinders per bar: vertices, faces, and the bar index of every face."""
        return tube_mesh(self.nodes, self.bars, self.diameter * scale / 2.0, sides)

# ---------------------------------------------------------------------------------------------
# tubes
def tube_mesh(P, bars, radius, sides=8):
    P = np.asarray(P, float)
    bars = np.asarray(bars, np.int64).reshape(-1, 2)
    b = len(bars)
    if b == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    r = np.broadcast_to(np.asarray(radius, float), (b,))
    a, c = P[bars[:, 0]], P[bars[:, 1]]
    d = c - a
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-15)
    ref = np.where(np.abs(d[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(d, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    t = 2 * np.pi * np.arange(sides) / sides
    ring = (np.cos(t)[None, :, None] * u[:, None] + np.sin(t)[None, :, None] * v[:, None])
    ring = ring * r[:, None, None]
    V = np.concatenate([a[:, None] + ring, c[:, None] + ring], axis=1).reshape(-1, 3)
    s = np.arange(sides)
    s1 = (s + 1) % sides
    quad = np.concatenate([np.stack([s, s1, sides + s1], 1),
                           np.stack([s, sides + s1, sides + s], 1)])
    F = (quad[None] + (2 * sides * np.arange(b))[:, None, None]).reshape(-1, 3)
    fb = np.repeat(np.arange(b), 2 * sides)
    return V, F, fb





# ---------------------------------------------------------------------------------------------
# helper constructors (tests, examples)
def _fixed(k: int, ids) -> np.ndarray:
    s = np.zeros(k, bool)
    s[list(ids)] = True
    return s


def cantilever(length: float = 1.0, n: int = 1, *, axis=(1.0, 0.0, 0.0), diameter=0.02,
               tip_load=(0.0, 0.0, -1000.0, 0.0, 0.0, 0.0), material=None,
               kind: int = STRAIGHT) -> Frame:
    """A straight cantilever of ``n`` equal bars along ``axis``, clamped at node 0, loaded at the
    tip with ``tip_load`` (Fx, Fy, Fz, Mx, My, Mz)."""
    ax = np.asarray(axis, float)
    ax = ax / np.linalg.norm(ax)
    P = np.outer(np.linspace(0, length, n + 1), ax)
    loads = np.zeros((n + 1, 6))
    loads[-1] = tip_load
    bars = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    if kind == CONTINUOUS:
        return Frame.from_chains(P, [np.arange(n + 1)], diameter=diameter,
                                 supports=_fixed(n + 1, [0]), loads=loads, material=material,
                                 name="cantilever")
    d = np.full(n, float(diameter))
    return Frame(P, bars, np.ones(n, np.int64), [], d, circle_area(d), _fixed(n + 1, [0]),
                 np.zeros(n + 1, np.int64), loads, material or default_material(), {},
                 "cantilever")


def l_frame(a: float = 1.0, b: float = 0.8, *, P: float = 1000.0, n: int = 1,
            diameter=0.02, material=None) -> Frame:
    """An L-shaped space frame: arm of length ``a`` along x from a clamp at the origin, then an
    arm of length ``b`` along y; a vertical load ``-P`` (z) at the free end.

    Tip deflection: δ = P b³/3EI + P a³/3EI + P b² a/GJ.
    """
    xs = np.linspace(0, a, n + 1)
    ys = np.linspace(0, b, n + 1)[1:]
    Pn = np.r_[np.c_[xs, 0 * xs, 0 * xs], np.c_[np.full_like(ys, a), ys, 0 * ys]]
    k = len(Pn)
    loads = np.zeros((k, 6))
    loads[-1, 2] = -P
    bars = np.stack([np.arange(k - 1), np.arange(1, k)], 1)
    d = np.full(k - 1, float(diameter))
    return Frame(Pn, bars, np.ones(k - 1, np.int64), [], d, circle_area(d), _fixed(k, [0]),
                 np.zeros(k, np.int64), loads, material or default_material(), {}, "l_frame")


def portal(width: float = 1.0, height: float = 1.0, *, H: float = 1000.0, n: int = 1,
           diameter=0.02, material=None) -> Frame:
    """A fixed-base portal in the xz plane: two columns of ``height``, a beam of ``width``,
    horizontal load ``H`` (x) at the top left corner. Bases clamped (all 6 DOF)."""
    z = np.linspace(0, height, n + 1)
    x = np.linspace(0, width, n + 1)
    left = np.c_[0 * z, 0 * z, z]
    beam = np.c_[x[1:], 0 * x[1:], np.full(n, height)]
    right = np.c_[np.full(n, width), np.zeros(n), z[::-1][1:]]
    Pn = np.r_[left, beam, right]
    k = len(Pn)
    loads = np.zeros((k, 6))
    loads[n, 0] = H
    bars = np.stack([np.arange(k - 1), np.arange(1, k)], 1)
    d = np.full(k - 1, float(diameter))
    return Frame(Pn, bars, np.ones(k - 1, np.int64), [], d, circle_area(d),
                 _fixed(k, [0, k - 1]), np.zeros(k, np.int64), loads,
                 material or default_material(), {}, "portal")


def grid_frame(nx: int = 4, ny: int = 3, spacing: float = 0.05, *, diameter=DEFAULT_DIAMETER,
               load: float = 100.0, material=None, z_wave: float = 0.0) -> Frame:
    """A small grid: ``ny`` continuous bars along x (chains of ``nx`` nodes) joined by straight
    bars along y at every node. Row 0 is clamped; the last row carries ``-load`` (z) in total.
    ``z_wave`` lifts the grid into a gentle wave (so it is not planar)."""
    xs = np.arange(nx) * spacing
    ys = np.arange(ny) * spacing
    X, Y = np.meshgrid(xs, ys)  # (ny, nx)
    Z = z_wave * np.sin(np.pi * X / max(xs[-1], 1e-9)) * np.cos(np.pi * Y / max(ys[-1], 1e-9))
    P = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(nx * ny).reshape(ny, nx)
    chains = [idx[r] for r in range(ny)]
    straight = np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)
    k = nx * ny
    loads = np.zeros((k, 6))
    loads[idx[-1], 2] = -load / nx
    return Frame.from_chains(P, chains, straight, diameter=diameter,
                             supports=_fixed(k, idx[0]), loads=loads, material=material,
                             name="grid")


def stool_unit(n_cont: int = 5, n_straight: int = 10, *, radius: float = 0.2,
               spacing: float = 0.04, height: float = 0.06, diameter=DEFAULT_DIAMETER,
               load: float = 500.0, lateral: float = 0.2, material=None,
               jitter: float = 0.0, seed: int = 0) -> Frame:
    """A stool-like unit on a vertical cylinder patch.

    ``n_cont`` continuous bars are horizontal arcs at heights ``0, height, 2 height, ...``;
    between each pair of neighbouring arcs ``n_straight`` vertical straight bars, ``spacing``
    apart along the arc, staggered by half a spacing from one gap to the next so that no two
    straight bars meet a continuous bar at one point. The bottom arc is clamped; the top arc
    carries ``load`` N downwards in total plus ``lateral·load`` radially inwards.
    ``jitter`` perturbs the non-support nodes (metres, uniform) to make the frame irregular.
    """
    rng = np.random.default_rng(seed)
    ds = spacing / radius  # angle between straight bars
    pts: list[np.ndarray] = []
    chains = []
    node_ang: list[dict] = []
    # straight-bar angles of gap g (between arcs g and g+1)
    gap_ang = [(np.arange(n_straight) + 0.5 + 0.5 * (g % 2)) * ds for g in range(n_cont - 1)]
    end = (n_straight + 1.0) * ds
    count = 0
    for r in range(n_cont):
        angs = set()
        if r > 0:
            angs |= {round(a, 12) for a in gap_ang[r - 1]}
        if r < n_cont - 1:
            angs |= {round(a, 12) for a in gap_ang[r]}
        angs |= {0.0, round(end, 12)}
        angs = np.array(sorted(angs))
        th = angs - end / 2
        arc = np.c_[radius * np.cos(th), radius * np.sin(th), np.full(len(th), r * height)]
        pts.append(arc)
        ids = np.arange(count, count + len(th))
        chains.append(ids)
        node_ang.append({round(a, 12): i for a, i in zip(angs, ids, strict=True)})
        count += len(th)
    P = np.concatenate(pts)
    straight = []
    for g in range(n_cont - 1):
        for a in gap_ang[g]:
            key = round(a, 12)
            straight.append((node_ang[g][key], node_ang[g + 1][key]))
    k = len(P)
    sup = np.zeros(k, bool)
    sup[chains[0]] = True
    if jitter > 0:
        free = ~sup
        P[free] += rng.uniform(-jitter, jitter, size=(free.sum(), 3))
    loads = np.zeros((k, 6))
    top = chains[-1]
    loads[top, 2] = -load / len(top)
    radial = -P[top, :2] / np.linalg.norm(P[top, :2], axis=1, keepdims=True)
    loads[top, :2] = lateral * load / len(top) * radial
    return Frame.from_chains(P, chains, straight, diameter=diameter, supports=sup, loads=loads,
                             material=material, name="stool_unit")


@dataclasses.dataclass(frozen=True, eq=False)
class OptHistory(PortType):
    """Per-iteration log of an optimization: objective and constraint violation (max over the
    constraints, in their dimensionless units), IPOPT's primal/dual infeasibilities, time."""

    iteration: np.ndarray
    objective: np.ndarray
    violation: np.ndarray
    inf_pr: np.ndarray
    inf_du: np.ndarray
    time: np.ndarray
    name: str = ""


    @classmethod
    def from_records(cls, records: list, name: str = "") -> OptHistory:
        def col(k):
            return np.array([np.nan if r.get(k) is None else float(r[k]) for r in records], float)

        return cls(np.arange(len(records)), col("objective"), col("violation"), col("inf_pr"),
                   col("inf_du"), col("time"), name)


# ---------------------------------------------------------------------------------------------
# FrameForm I pipeline values
def segment_vertices(loop, segment, s) -> np.ndarray:
    """Vertex ids of boundary segment ``s`` in loop order, both corners included."""
    idx = np.flatnonzero(segment == s)
    if not len(idx):
        return np.zeros(0, np.int64)
    n = len(loop)
    # segments are contiguous in the cyclic loop; start where the previous vertex is not s
    start = idx[0]
    if len(idx) < n:
        while segment[(start - 1) % n] == s:
            start = (start - 1) % n
    k = len(idx)
    ids = [(start + j) % n for j in range(k + 1)]  # include the next corner
    return loop[ids]


@dataclasses.dataclass(frozen=True, eq=False)
class FrameStripes(PortType):
    """Everything later FrameForm steps need from ``frame.stripes``.

    mesh; field: the continuous-bar line field d (DirectionField, n = 2); continuous and
    straight: the two stripe patterns; density_cont / density_straight: (n,) stripes per metre;
    stress: (n,) governing stress magnitude (Pa); bounds: the spacing targets (m) as a dict;
    principal: which principal stress d follows.
    """

    mesh: Mesh
    field: DirectionField
    continuous: StripePattern
    straight: StripePattern
    density_cont: np.ndarray
    density_straight: np.ndarray
    stress: np.ndarray
    bounds: dict = dataclasses.field(default_factory=dict)
    principal: str = "first"
    name: str = "frame_stripes"

    def direction_vectors(self) -> np.ndarray:
        """(n, 3) unit continuous-bar direction per vertex (sign arbitrary)."""
        z = np.asarray(self.field.z, complex)
        e1 = np.asarray(self.field.e1)
        nrm = np.asarray(self.field.normal)
        e2 = np.cross(nrm, e1)
        phi = 0.5 * np.angle(z)
        return np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2


@dataclasses.dataclass(frozen=True, eq=False)
class Decomposition(PortType):
    """The whole surface with its units and cuts (for pictures and the CLI report).

    mesh; face_unit: (m,) unit of every face; cuts: list of (k, 3) cut polylines (on mesh
    edges); cut_ends: per cut the two ends' targets; seeds: (s, 3); figures: counts and the
    automatic mode's per-unit criteria.
    """

    mesh: Mesh
    face_unit: np.ndarray
    cuts: list
    cut_ends: list
    seeds: list
    figures: dict = dataclasses.field(default_factory=dict)
    name: str = "decomposition"


@dataclasses.dataclass(frozen=True, eq=False)
class UnitParameterization(PortType):
    """The two parameterizations of one unit.

    unit: the Patch; u, v: (n,) per-vertex values in [0, 1] (continuous bars are isolines of
    u at ``k/n_u``, straight bars follow isolines of v at multiples of ``1/n_v``); loop: the
    boundary loop (unit vertex ids); segment: (len(loop),) segment id 0..3 per loop vertex
    (corners belong to the segment they start); corners: 4 unit vertex ids; u0, u1, v0, v1:
    the segment ids with the Dirichlet values; zipped: segment ids with zipper values;
    direction: (n, 3) continuous-bar direction; density_cont, density_straight: (n,) 1/m;
    figures: level counts and spacing statistics.
    """

    unit: Patch
    u: np.ndarray
    v: np.ndarray
    n_u: int
    n_v: int
    loop: np.ndarray
    segment: np.ndarray
    corners: np.ndarray
    u0: int
    u1: int
    v0: int
    v1: int
    zipped: list
    direction: np.ndarray
    density_cont: np.ndarray
    density_straight: np.ndarray
    figures: dict = dataclasses.field(default_factory=dict)
    name: str = ""

    @property
    def mesh(self) -> Mesh:
        return self.unit.mesh

    def segment_vertices(self, s: int) -> np.ndarray:
        """Unit vertex ids of segment s, in loop order, both corners included."""
        return segment_vertices(self.loop, self.segment, s)


@dataclasses.dataclass(frozen=True, eq=False)
class FabSequence(PortType):
    """steps: list of dicts (see :func:`fabrication_sequence`); figures: counts."""

    steps: list
    figures: dict = dataclasses.field(default_factory=dict)
    name: str = ""

    def to_json(self) -> dict:
        return {"type": "FabSequence", "version": 1, "name": self.name,
                "units": "m, deg", "figures": self.figures, "steps": self.steps}
