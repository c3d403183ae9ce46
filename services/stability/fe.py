"""The finite-element cross-check of §3.1.1 (Figure 3.2): the assembly as one bonded solid.

What it is. A linear-elastic FE model of a voxel assembly in which every interface is tied,
the continuum the thesis sets beside its force balance. It is a cross-check, never the
planner's oracle, for §3.1.1's two reasons: (1) a continuum fails in compression at
H* = C_max / (rho g a^2) = 1324 m, while a real vertical joint parts in tension at
3T / (rho g a^2) = 3.18 m (eq. 3.1), and a bonded model carries tension across a joint that
has parted, so its error is one-sided (it misses instabilities, never invents one); (2) it
returns fields over a mesh, and neither the displacement nor the peak von Mises stress (which
does not converge at re-entrant corners) is a mesh-independent per-block verdict.
``services.stability.equilibrium.analyse`` is the oracle; this module only reports.

Formulation. Each occupied cell is split into refine^3 cubes of side h = a / refine, each an
8-node trilinear hexahedron with Wilson-Taylor incompatible modes ("Hex8I", Abaqus' C3D8I):
nine internal bubble modes (1 - xi_m^2) per element, one per direction m and component,
condensed statically, K_e = K_uu - K_ua K_aa^-1 K_au, over 2x2x2 Gauss points. Why: a plain
trilinear hex locks in bending (parasitic shear): a 20-cell cantilever one cell square, the
thinnest beam the lattice has, comes out 39 % too stiff at refine = 1 and 15 % at refine = 2.
The bubble modes reproduce pure bending exactly on rectangular elements: the same beam is
within 1 % of Euler-Bernoulli at refine = 1 (tests/services/stability/test_fe.py), with the
dofs of plain Hex8, where a 20- or 27-node element would roughly triple them.
On cubes the Jacobian is constant, so the element passes the patch test without Taylor's
correction, and the bubble derivatives vanish at the centre, so the centre stress is
D B(0) u_e. All elements are the same cube: K_e is computed once and scaled (K_e is linear in
h for 3D elasticity) and scattered with COO indices. The free-dof block is factorised by
SuperLU (symmetric mode, no pivoting: K is SPD) in a geometric nested-dissection order of the
lattice nodes; a direct solve because slender lattices (cantilevers, stairs) are too
ill-conditioned for a Jacobi-preconditioned CG, and scipy has no incomplete Cholesky or AMG.

Material (Figure 3.2, after Abdel-Rahman [27]): E = 0.2 GPa, nu = 0.36, rho = 137 kg/m^3;
a block with an explicit ``mass_kg`` gets the density that gives that mass. Boundary: every
node on the ground plane z = 0 (bottom faces of layer k = 0) fixed in x, y and z. Loads, all
downward: self-weight rho g h^3 / 8 to each node of each element (the consistent load of a
uniform body force); each robot's weight m g split between its feet by eq. 3.7 (the oracle's
``robot_loads``: 50/50 without ``com_m``), each foot's share spread evenly over its cells' top
faces, and each face's load a quarter to each corner of each element face on it. Stress is
compared to the bearing strength of Table A.1 (1.78 MPa).

Units and frames: SI (metres, newtons, pascals, seconds), lattice metres with cell (0,0,0)'s
min corner at the origin, z up (``proto.lattice``); cell (i, j, k) spans [i, i+1) * a in x.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from proto.lattice import BEARING_STRENGTH_PA, DENSITY_KG_PER_M3, GRAVITY_M_PER_S2, PITCH_M
from services.stability.errors import BadLoadError, BadStructureError
from services.stability.loads import robot_loads
from services.stability.model import MODELS
from services.stability.structure import index_blocks
from services.stability.types import Block, RobotStance

YOUNGS_MODULUS_PA: Final[float] = 0.2e9
"""E of the tied-interface continuum, 0.2 GPa (Figure 3.2, after Abdel-Rahman [27])."""

POISSON_RATIO: Final[float] = 0.36
"""nu of the continuum (Figure 3.2)."""

FE_DENSITY_KG_PER_M3: Final[float] = DENSITY_KG_PER_M3
"""rho of the continuum, 137 kg/m^3 (Figure 3.2; the lattice's effective density, Table A.2)."""

FE_BEARING_STRENGTH_PA: Final[float] = BEARING_STRENGTH_PA
"""The allowable stress the peak von Mises stress is compared to: 1.78 MPa, C_max over one
75 x 75 mm face (Table A.1, which names the FE cross-check as its only user)."""

FE_MAX_ELEMENTS: Final[int] = 25_000
"""Most hexahedra (cells x refine^3) one solve takes. A solid 27^3 cube (19,683 cells, 63,504
dofs), the worst case for fill, factorises in about 12 s on two cores (``bench/fe.py``); the
factor's time grows about as n^2 for solid 3D meshes, so the limit keeps a solve under a
minute and its memory near a gigabyte."""

_DISSECTION_LEAF_NODES: Final[int] = 64
"""Node sets this small are not cut further by the nested-dissection ordering."""

_CORNERS: Final[NDArray[np.int64]] = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
    dtype=np.int64,
)
"""(8, 3) local node offsets of a hexahedron, in element sizes; nodes 4..7 are the top face."""


class FeStructureError(BadStructureError, ValueError):
    """A block list the FE cross-check cannot mesh: empty, k < 0, over FE_MAX_ELEMENTS, a part
    not tied to the ground through shared faces (a mechanism), or any BadStructureError."""


class FeLoadError(BadLoadError, ValueError):
    """A robot stance the FE cross-check cannot apply (the oracle's BadLoadError cases)."""


@dataclass(frozen=True)
class HexMesh:
    """Cubic hexahedra on a refined lattice.

    node_grid: (n_nodes, 3) int64 node positions in element sizes. nodes_m: (n_nodes, 3)
    float64 metres. elements: (n_elements, 8) int64 node indices (``_CORNERS`` order).
    element_cell: (n_elements,) int64 index of the cell each element lies in. size_m: the
    element side h. refine: elements per cell edge.
    """

    node_grid: NDArray[np.int64]
    nodes_m: NDArray[np.float64]
    elements: NDArray[np.int64]
    element_cell: NDArray[np.int64]
    size_m: float
    refine: int

    @property
    def n_nodes(self) -> int:
        return int(self.nodes_m.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.elements.shape[0])


@dataclass(frozen=True)
class FeSolution:
    """One linear solve. displacement_m: (n_nodes, 3) float64. von_mises_pa: (n_elements,)
    float64 at element centres. reaction_n: (3,) float64 total force the fixed nodes exert on
    the body. n_dofs: free dofs solved for."""

    displacement_m: NDArray[np.float64]
    von_mises_pa: NDArray[np.float64]
    reaction_n: NDArray[np.float64]
    n_dofs: int
    assemble_s: float
    solve_s: float


@dataclass(frozen=True)
class FeReport:
    """The FE cross-check of one assembly state (no verdict per block: see the module).

    block_ids: (B,) in input order. nodes_m: (n_nodes, 3) float64 metres. displacement_m:
    (n_nodes, 3) float64 metres. max_displacement_m: largest |u|, at node position
    max_displacement_at_m (3,). block_max_displacement_m: (B,) largest |u| over each block's
    element nodes. von_mises_pa: (n_elements,) at element centres, element_block (n_elements,)
    int64 the block of each. peak_von_mises_pa at peak_von_mises_at_m (3,), the element centre.
    within_bearing: peak <= bearing_strength_pa. applied_load_n: total downward load (self-weight
    and robots); ground_reaction_n (3,) the fixed nodes' total force on the body (balances it).
    """

    block_ids: tuple[str, ...]
    nodes_m: NDArray[np.float64]
    displacement_m: NDArray[np.float64]
    max_displacement_m: float
    max_displacement_at_m: NDArray[np.float64]
    block_max_displacement_m: NDArray[np.float64]
    von_mises_pa: NDArray[np.float64]
    element_block: NDArray[np.int64]
    peak_von_mises_pa: float
    peak_von_mises_at_m: NDArray[np.float64]
    bearing_strength_pa: float
    within_bearing: bool
    applied_load_n: float
    ground_reaction_n: NDArray[np.float64]
    refine: int
    n_nodes: int
    n_elements: int
    n_dofs: int
    assemble_s: float
    solve_s: float


def elasticity_matrix_pa(
    youngs_pa: float = YOUNGS_MODULUS_PA, poisson: float = POISSON_RATIO
) -> NDArray[np.float64]:
    """(6, 6) isotropic D, pascals, strains ordered xx, yy, zz, yz, xz, xy (engineering shear)."""
    lam = youngs_pa * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson))
    mu = youngs_pa / (2.0 * (1.0 + poisson))
    d = np.zeros((6, 6))
    d[:3, :3] = lam
    d[np.arange(3), np.arange(3)] += 2.0 * mu
    d[np.arange(3, 6), np.arange(3, 6)] = mu
    return d


def _strain_matrix(grad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6, 3 n) strain-displacement matrix of n scalar fields with (n, 3) spatial gradients."""
    n = grad.shape[0]
    b = np.zeros((6, 3 * n))
    gx, gy, gz = grad[:, 0], grad[:, 1], grad[:, 2]
    b[0, 0::3], b[1, 1::3], b[2, 2::3] = gx, gy, gz
    b[3, 1::3], b[3, 2::3] = gz, gy
    b[4, 0::3], b[4, 2::3] = gz, gx
    b[5, 0::3], b[5, 1::3] = gy, gx
    return b


def _hex_gradients(xi: NDArray[np.float64], size_m: float) -> NDArray[np.float64]:
    """(8, 3) spatial gradients (1/m) of the trilinear shape functions at natural point xi."""
    s = 2.0 * _CORNERS.astype(np.float64) - 1.0
    factors = 1.0 + s * xi
    grad = np.empty((8, 3))
    for m in range(3):
        others = [o for o in range(3) if o != m]
        grad[:, m] = s[:, m] * factors[:, others[0]] * factors[:, others[1]] / 8.0
    return grad * (2.0 / size_m)


def hex8i_stiffness(size_m: float, d_pa: NDArray[np.float64]) -> NDArray[np.float64]:
    """(24, 24) condensed stiffness (N/m) of a cube of side ``size_m`` with incompatible modes.

    Dofs ordered node-major (u_x, u_y, u_z of node 0, then node 1, ...), nodes as ``_CORNERS``.
    """
    gauss = np.array([-1.0, 1.0]) / np.sqrt(3.0)
    weight = (size_m / 2.0) ** 3
    k_uu = np.zeros((24, 24))
    k_ua = np.zeros((24, 9))
    k_aa = np.zeros((9, 9))
    for xi in np.array(np.meshgrid(gauss, gauss, gauss, indexing="ij")).reshape(3, -1).T:
        b = _strain_matrix(_hex_gradients(xi, size_m))
        g = _strain_matrix(np.diag(-2.0 * xi * (2.0 / size_m)))
        k_uu += weight * b.T @ d_pa @ b
        k_ua += weight * b.T @ d_pa @ g
        k_aa += weight * g.T @ d_pa @ g
    k = k_uu - k_ua @ np.linalg.solve(k_aa, k_ua.T)
    return np.asarray(0.5 * (k + k.T), dtype=np.float64)


def mesh_cells(cells: NDArray[np.int64], refine: int = 1, pitch_m: float = PITCH_M) -> HexMesh:
    """The hexahedra of ``cells`` ((n, 3) int64 lattice indices), each cell cut into refine^3."""
    if refine < 1:
        raise FeStructureError(f"refine is {refine}; it must be an integer >= 1", "refine")
    sub = np.stack(np.meshgrid(*[np.arange(refine)] * 3, indexing="ij"), -1).reshape(-1, 3)
    grid = (cells[:, None, :] * refine + sub[None, :, :]).reshape(-1, 3)
    corners = (grid[:, None, :] + _CORNERS[None, :, :]).reshape(-1, 3)
    low = corners.min(axis=0)
    dims = corners.max(axis=0) - low + 1
    rel = corners - low
    keys = (rel[:, 0] * dims[1] + rel[:, 1]) * dims[2] + rel[:, 2]
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    node_grid = (
        np.stack(
            [
                unique_keys // (dims[1] * dims[2]),
                (unique_keys // dims[2]) % dims[1],
                unique_keys % dims[2],
            ],
            axis=1,
        ).astype(np.int64)
        + low
    )
    size_m = pitch_m / refine
    return HexMesh(
        node_grid=node_grid,
        nodes_m=node_grid.astype(np.float64) * size_m,
        elements=inverse.reshape(-1, 8).astype(np.int64),
        element_cell=np.repeat(np.arange(cells.shape[0], dtype=np.int64), refine**3),
        size_m=size_m,
        refine=refine,
    )


def self_weight_n(mesh: HexMesh, density_kg_per_m3: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n_nodes, 3) consistent nodal self-weight, newtons, for (n_elements,) densities."""
    per_node_n = density_kg_per_m3 * GRAVITY_M_PER_S2 * mesh.size_m**3 / 8.0
    force = np.zeros((mesh.n_nodes, 3))
    force[:, 2] = -np.bincount(
        mesh.elements.ravel(), np.repeat(per_node_n, 8), minlength=mesh.n_nodes
    )
    return force


def top_face_loads_n(
    mesh: HexMesh, cell: NDArray[np.int64], force_n: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n_nodes, 3) nodal forces of downward loads ``force_n`` (n,) newtons spread evenly over
    the top faces of cells ``cell`` (n,) (indices into the meshed cells; repeats add)."""
    r = mesh.refine
    per_cell = np.bincount(cell, force_n, minlength=int(mesh.element_cell.max()) + 1)
    top = mesh.node_grid[mesh.elements[:, 4], 2] % r == 0  # the element's top is a cell top
    loaded = np.flatnonzero(top & (per_cell[mesh.element_cell] != 0.0))
    share_n = per_cell[mesh.element_cell[loaded]] / (4.0 * r * r)
    force = np.zeros((mesh.n_nodes, 3))
    force[:, 2] = -np.bincount(
        mesh.elements[loaded, 4:].ravel(), np.repeat(share_n, 4), minlength=mesh.n_nodes
    )
    return force


def _dissection_order(node_grid: NDArray[np.int64], nodes: NDArray[np.int64]) -> NDArray[np.int64]:
    """``nodes`` in geometric nested-dissection order: cut the set across its longest extent by
    one plane of nodes (no element spans it), order each half the same way, the plane last.

    Elements only join adjacent node layers, so the plane separates the halves exactly and the
    factor of the reordered stiffness stays confined to the separators: on a 22^3 cube this
    halves SuperLU's time against its best built-in ordering (MMD on A^T + A)."""
    parts: list[NDArray[np.int64]] = []
    stack: list[tuple[NDArray[np.int64], int]] = [(nodes, 0)]
    while stack:
        idx, state = stack.pop()
        if state == 1:  # a separator, placed after both halves pushed before it
            parts.append(idx)
            continue
        points = node_grid[idx]
        extent = points.max(axis=0) - points.min(axis=0) if idx.size else np.zeros(3)
        axis = int(np.argmax(extent))
        if idx.size <= _DISSECTION_LEAF_NODES or extent[axis] < 2:
            parts.append(idx)
            continue
        coord = points[:, axis]
        cut = int(np.clip(np.median(coord), coord.min() + 1, coord.max() - 1))
        stack.append((idx[coord == cut], 1))
        stack.append((idx[coord > cut], 0))
        stack.append((idx[coord < cut], 0))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def solve_mesh(
    mesh: HexMesh,
    fixed: NDArray[np.bool_],
    force_n: NDArray[np.float64],
    youngs_pa: float = YOUNGS_MODULUS_PA,
    poisson: float = POISSON_RATIO,
) -> FeSolution:
    """Solve K u = f with the nodes where ``fixed`` ((n_nodes,) bool) is true clamped.

    force_n: (n_nodes, 3) nodal forces, newtons. The caller makes sure the clamp holds every
    face-connected part (else K is singular and SuperLU raises).
    """
    t0 = time.perf_counter()
    d_pa = elasticity_matrix_pa(youngs_pa, poisson)
    k_e = hex8i_stiffness(mesh.size_m, d_pa)
    dofs = (mesh.elements[:, :, None] * 3 + np.arange(3)).reshape(-1, 24)
    n_dof = 3 * mesh.n_nodes
    fixed_dof = np.repeat(fixed, 3)
    n_free = int(np.count_nonzero(~fixed_dof))
    order = _dissection_order(mesh.node_grid, np.flatnonzero(~fixed))
    free_index = np.full(n_dof, -1, dtype=np.int64)
    free_index[(order[:, None] * 3 + np.arange(3)).ravel()] = np.arange(n_free)
    fixed_index = np.full(n_dof, -1, dtype=np.int64)
    fixed_index[fixed_dof] = np.arange(n_dof - n_free)
    rows = np.repeat(dofs, 24, axis=1).ravel()
    cols = np.tile(dofs, (1, 24)).ravel()
    data = np.tile(k_e.ravel(), mesh.n_elements)
    r_free, c_free = free_index[rows], free_index[cols]
    inner = (r_free >= 0) & (c_free >= 0)
    k_ff = sp.csc_matrix((data[inner], (r_free[inner], c_free[inner])), shape=(n_free, n_free))
    edge = (fixed_index[rows] >= 0) & (c_free >= 0)
    k_cf = sp.csr_matrix(
        (data[edge], (fixed_index[rows[edge]], c_free[edge])), shape=(n_dof - n_free, n_free)
    )
    f = force_n.ravel()
    t1 = time.perf_counter()
    free_dof = free_index >= 0
    f_free = np.zeros(n_free)
    f_free[free_index[free_dof]] = f[free_dof]
    lu = spla.splu(
        k_ff, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
    )
    u_free = lu.solve(f_free)
    t2 = time.perf_counter()
    u = np.zeros(n_dof)
    u[free_dof] = u_free[free_index[free_dof]]
    reaction = np.zeros(n_dof)
    reaction[fixed_dof] = k_cf @ u_free - f[fixed_dof]
    b0 = _strain_matrix(_hex_gradients(np.zeros(3), mesh.size_m))
    s = u[dofs] @ (d_pa @ b0).T
    von_mises = np.sqrt(
        0.5 * ((s[:, 0] - s[:, 1]) ** 2 + (s[:, 1] - s[:, 2]) ** 2 + (s[:, 2] - s[:, 0]) ** 2)
        + 3.0 * (s[:, 3] ** 2 + s[:, 4] ** 2 + s[:, 5] ** 2)
    )
    return FeSolution(
        displacement_m=u.reshape(-1, 3),
        von_mises_pa=von_mises,
        reaction_n=reaction.reshape(-1, 3).sum(axis=0),
        n_dofs=n_free,
        assemble_s=t1 - t0,
        solve_s=t2 - t1,
    )


def _check_grounded(cells: NDArray[np.int64]) -> None:
    """Raise unless every face-connected part of ``cells`` reaches layer k = 0."""
    low = cells.min(axis=0) - 1
    dims = cells.max(axis=0) - low + 2
    rel = cells - low
    keys = (rel[:, 0] * dims[1] + rel[:, 1]) * dims[2] + rel[:, 2]
    order = np.argsort(keys)
    sorted_keys = keys[order]
    heads, tails = [], []
    for step in (dims[1] * dims[2], dims[2], 1):
        pos = np.searchsorted(sorted_keys, keys + step)
        pos = np.minimum(pos, len(keys) - 1)
        hit = sorted_keys[pos] == keys + step
        heads.append(np.flatnonzero(hit))
        tails.append(order[pos[hit]])
    head, tail = np.concatenate(heads), np.concatenate(tails)
    n = cells.shape[0]
    graph = sp.coo_matrix((np.ones(head.size), (head, tail)), shape=(n, n))
    _, label = csgraph.connected_components(graph, directed=False)
    grounded = np.zeros(int(label.max()) + 1, dtype=bool)
    grounded[label[cells[:, 2] == 0]] = True
    if not grounded[label].all():
        bad = tuple(int(v) for v in cells[int(np.argmin(grounded[label]))])
        raise FeStructureError(
            f"cell {bad} is not tied to the ground through shared faces: the bonded body has "
            "a part that can move rigidly, which linear FE cannot solve (the force balance can)",
            "blocks",
        )


def fe_analyse(
    blocks: Sequence[Block], stances: Sequence[RobotStance] = (), refine: int = 1
) -> FeReport:
    """The tied-interface FE cross-check of one assembly state (see the module docstring).

    blocks: the assembly (``Block.cells`` (n, 3) int64, k >= 0); stances: robots on top cells;
    refine: elements per cell edge. Raises FeStructureError / FeLoadError (both ValueErrors)
    for input it cannot take; a weak structure is an answer (``within_bearing``), not an error.
    """
    if len(blocks) == 0:
        raise FeStructureError("no blocks: the FE cross-check needs at least one cell", "blocks")
    if not isinstance(refine, int) or refine < 1:
        raise FeStructureError(f"refine is {refine!r}; it must be an integer >= 1", "refine")
    model = MODELS["milabot"]
    try:
        structure = index_blocks(blocks, model)
        foot = robot_loads(structure, model, stances, field="stances")
    except BadStructureError as exc:
        raise FeStructureError(exc.message, exc.field) from exc
    except BadLoadError as exc:
        raise FeLoadError(exc.message, exc.field) from exc
    cells = structure.cells
    n_elements = cells.shape[0] * refine**3
    if n_elements > FE_MAX_ELEMENTS:
        raise FeStructureError(
            f"{cells.shape[0]} cells at refine={refine} make {n_elements} elements, over "
            f"FE_MAX_ELEMENTS = {FE_MAX_ELEMENTS}",
            "blocks",
        )
    _check_grounded(cells)
    mesh = mesh_cells(cells, refine)
    cell_volume_m3 = PITCH_M**3
    counts = np.diff(structure.block_start)
    explicit = np.array([b.mass_kg is not None for b in blocks])
    block_density = np.where(
        explicit, structure.mass_kg / (counts * cell_volume_m3), FE_DENSITY_KG_PER_M3
    )
    element_block = structure.owner[mesh.element_cell]
    force = self_weight_n(mesh, block_density[element_block])
    if foot.cell.size:
        force += top_face_loads_n(mesh, foot.cell, foot.force_n)
    solution = solve_mesh(mesh, mesh.node_grid[:, 2] == 0, force)
    magnitude = np.linalg.norm(solution.displacement_m, axis=1)
    at = int(np.argmax(magnitude))
    block_max = np.zeros(structure.n_blocks)
    np.maximum.at(block_max, element_block, magnitude[mesh.elements].max(axis=1))
    peak = int(np.argmax(solution.von_mises_pa))
    peak_pa = float(solution.von_mises_pa[peak])
    return FeReport(
        block_ids=structure.block_ids,
        nodes_m=mesh.nodes_m,
        displacement_m=solution.displacement_m,
        max_displacement_m=float(magnitude[at]),
        max_displacement_at_m=mesh.nodes_m[at],
        block_max_displacement_m=block_max,
        von_mises_pa=solution.von_mises_pa,
        element_block=element_block,
        peak_von_mises_pa=peak_pa,
        peak_von_mises_at_m=mesh.nodes_m[mesh.elements[peak]].mean(axis=0),
        bearing_strength_pa=FE_BEARING_STRENGTH_PA,
        within_bearing=peak_pa <= FE_BEARING_STRENGTH_PA,
        applied_load_n=float(-force[:, 2].sum()),
        ground_reaction_n=solution.reaction_n,
        refine=refine,
        n_nodes=mesh.n_nodes,
        n_elements=mesh.n_elements,
        n_dofs=solution.n_dofs,
        assemble_s=solution.assemble_s,
        solve_s=solution.solve_s,
    )
