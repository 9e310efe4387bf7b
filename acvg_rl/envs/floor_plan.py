"""Seeded grid floor plans of corridors and rooms: the world the EgoCorridor robot drives in."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Wall materials are 1..NUM_MATERIALS in `FloorPlan.walls` (0 is free floor); see the renderer's palette.
NUM_MATERIALS = 12
#: What a ray sees on a wall face (`RayHits.decor`).
DECOR_NONE, DECOR_POSTER, DECOR_MARKER = 0, 1, 2
#: `FloorPlan.decor` bits: a marker doorway on the cell's west (x-min), east, south (y-min) or north face;
#: a poster on every face.
FACE_W, FACE_E, FACE_S, FACE_N, POSTER = 1, 2, 4, 8, 16

_CORRIDOR_WIDTH = 2  # cells: 1 m at the default 0.5 m cell, a narrow lab corridor for a 14 cm robot
_MATERIAL_BLOCK = 3  # wall cells of one material run in blocks, so colours change every ~1.5 m along a wall


@dataclass
class FloorPlan:
    """An axis-aligned grid world: wall cells with materials and decorations, plus a walking graph.

    walls: int16 [rows, cols] (row = y, col = x), 0 free, else a material in 1..NUM_MATERIALS.
    decor: uint8 [rows, cols], per wall cell FACE_* bits (marker doorways) | POSTER.
    nodes: float32 [N, 2] (x, y) metres of corridor junction centres; edges: index pairs of nodes joined by a
    straight free corridor (pedestrians walk them).
    """

    walls: np.ndarray
    decor: np.ndarray
    nodes: np.ndarray
    edges: tuple[tuple[int, int], ...]
    cell_size: float = 0.5
    seed: int | None = None
    neighbours: list[list[int]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.walls = np.asarray(self.walls, dtype=np.int16)
        self.decor = np.asarray(self.decor, dtype=np.uint8)
        self.nodes = np.asarray(self.nodes, dtype=np.float32).reshape(-1, 2)
        if self.walls.shape != self.decor.shape or self.walls.ndim != 2:
            raise ValueError(f"walls {self.walls.shape} and decor {self.decor.shape} must be the same 2-D shape")
        self.neighbours = [[] for _ in range(len(self.nodes))]
        for a, b in self.edges:
            self.neighbours[a].append(b)
            self.neighbours[b].append(a)

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) in metres."""
        return self.walls.shape[1] * self.cell_size, self.walls.shape[0] * self.cell_size

    def is_wall(self, x: float, y: float) -> bool:
        """Whether the point (metres) is inside a wall cell or outside the plan."""
        ix, iy = int(np.floor(x / self.cell_size)), int(np.floor(y / self.cell_size))
        rows, cols = self.walls.shape
        return not (0 <= ix < cols and 0 <= iy < rows) or bool(self.walls[iy, ix])

    def spawn_pose(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """A node centre facing along one of its corridors (a pose with room to drive)."""
        if len(self.nodes) == 0:
            free = np.argwhere(self.walls == 0)
            iy, ix = free[rng.integers(len(free))]
            return (ix + 0.5) * self.cell_size, (iy + 0.5) * self.cell_size, float(rng.uniform(-np.pi, np.pi))
        i = int(rng.integers(len(self.nodes)))
        x, y = self.nodes[i]
        if self.neighbours[i]:
            j = self.neighbours[i][int(rng.integers(len(self.neighbours[i])))]
            dx, dy = self.nodes[j] - self.nodes[i]
            theta = float(np.arctan2(dy, dx))
        else:
            theta = float(rng.integers(4)) * np.pi / 2
        return float(x), float(y), theta

    @classmethod
    def generate(cls, seed: int, cell_size: float = 0.5, lattice: tuple[int, int] | None = None) -> FloorPlan:
        """A random plan: a lattice of junctions joined by a spanning tree of corridors plus loops, some rooms.

        Loops make dead ends rare. At each junction some branches get yellow marker doorways at the ends of
        the other corridors' walls, on the branch's side: a cue, seen from afar, of where a turn leads.
        """
        rng = np.random.default_rng(seed)
        nx, ny = lattice if lattice is not None else (int(rng.integers(3, 5)), int(rng.integers(3, 5)))
        # Node block corners (top-left cell of a 2x2 block); gaps vary so plans differ in proportions.
        xs = 2 + np.concatenate([[0], np.cumsum(rng.integers(5, 9, size=nx - 1))])
        ys = 2 + np.concatenate([[0], np.cumsum(rng.integers(5, 9, size=ny - 1))])
        cols, rows = int(xs[-1]) + _CORRIDOR_WIDTH + 2, int(ys[-1]) + _CORRIDOR_WIDTH + 2
        free = np.zeros((rows, cols), dtype=bool)
        corner = [(int(xs[i]), int(ys[j])) for j in range(ny) for i in range(nx)]

        candidates = [(j * nx + i, j * nx + i + 1) for j in range(ny) for i in range(nx - 1)]
        candidates += [(j * nx + i, (j + 1) * nx + i) for j in range(ny - 1) for i in range(nx)]
        order = rng.permutation(len(candidates))
        parent = list(range(nx * ny))

        def root(a: int) -> int:
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        edges, spare = [], []
        for k in order:  # Kruskal on random order: a uniform-ish spanning tree, every node reachable
            a, b = candidates[k]
            if root(a) != root(b):
                parent[root(a)] = root(b)
                edges.append((a, b))
            else:
                spare.append((a, b))
        degree = np.zeros(nx * ny, dtype=int)
        for a, b in edges:
            degree[a] += 1
            degree[b] += 1
        for a, b in spare:  # loops: always close a dead end when possible, sometimes elsewhere
            if degree[a] == 1 or degree[b] == 1 or rng.random() < 0.25:
                edges.append((a, b))
                degree[a] += 1
                degree[b] += 1

        w = _CORRIDOR_WIDTH
        for a, b in edges:
            (xa, ya), (xb, yb) = corner[a], corner[b]
            free[min(ya, yb):max(ya, yb) + w, min(xa, xb):max(xa, xb) + w] = True
        rooms = rng.random(nx * ny) < 0.3
        for n in np.flatnonzero(rooms):
            x0, y0 = corner[n]
            hw, hh = int(rng.integers(1, 3)), int(rng.integers(1, 3))
            free[max(1, y0 - hh):min(rows - 1, y0 + w + hh), max(1, x0 - hw):min(cols - 1, x0 + w + hw)] = True

        blocks = rng.integers(1, NUM_MATERIALS + 1, size=(rows // _MATERIAL_BLOCK + 1, cols // _MATERIAL_BLOCK + 1))
        iy, ix = np.mgrid[0:rows, 0:cols]
        walls = np.where(free, 0, blocks[iy // _MATERIAL_BLOCK, ix // _MATERIAL_BLOCK]).astype(np.int16)

        decor = np.zeros((rows, cols), dtype=np.uint8)
        near_free = np.zeros_like(free)
        near_free[1:] |= free[:-1]
        near_free[:-1] |= free[1:]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        decor[(walls > 0) & near_free & (rng.random((rows, cols)) < 0.07)] = POSTER

        neighbours = [[] for _ in range(nx * ny)]
        for a, b in edges:
            neighbours[a].append(b)
            neighbours[b].append(a)
        for n in range(nx * ny):
            if len(neighbours[n]) < 3:
                continue
            for m in neighbours[n]:
                if rng.random() < 0.5:
                    _mark_branch(walls, decor, corner[n], corner[m])

        nodes = np.array([(x + w / 2, y + w / 2) for x, y in corner], dtype=np.float32) * cell_size
        return cls(walls, decor, nodes, tuple(edges), cell_size=cell_size, seed=seed)

    @classmethod
    def from_ascii(cls, rows: Sequence[str], cell_size: float = 0.5) -> FloorPlan:
        """A hand-drawn plan (tests, demos): '#' wall, '.' free, 'o' free node, 'P' poster wall, 'M' wall with
        a marker doorway on every face. Row i is y = (i + 0.5) * cell_size, column j is x = (j + 0.5) * cell_size.

        Nodes on one row or column with only free cells between them are joined by an edge.
        """
        grid = np.array([list(r) for r in rows])
        walls = np.where(np.isin(grid, ["#", "P", "M"]), 1, 0).astype(np.int16)
        # Deterministic material variation so hand-drawn plans are textured too.
        iy, ix = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
        walls = walls * (1 + (ix // _MATERIAL_BLOCK * 5 + iy // _MATERIAL_BLOCK * 3) % NUM_MATERIALS)
        decor = np.where(grid == "P", POSTER, np.where(grid == "M", FACE_W | FACE_E | FACE_S | FACE_N, 0))
        cells = [tuple(c) for c in np.argwhere(grid == "o")]  # (row, col)
        edges = []
        for a in range(len(cells)):
            for b in range(a + 1, len(cells)):
                (ra, ca), (rb, cb) = cells[a], cells[b]
                if ra == rb and not walls[ra, min(ca, cb):max(ca, cb) + 1].any():
                    edges.append((a, b))
                elif ca == cb and not walls[min(ra, rb):max(ra, rb) + 1, ca].any():
                    edges.append((a, b))
        nodes = np.array([((c + 0.5) * cell_size, (r + 0.5) * cell_size) for r, c in cells], dtype=np.float32)
        return cls(walls, decor.astype(np.uint8), nodes, tuple(edges), cell_size=cell_size)


def _mark_branch(walls: np.ndarray, decor: np.ndarray, here: tuple[int, int], there: tuple[int, int]) -> None:
    """Mark the branch from junction block `here` toward `there` (block corners, in cells).

    The two wall cells at the branch's mouth end the walls of the two corridors beside it; their faces
    toward those corridors get a doorway, so a robot arriving along either sees it on the branch's side.
    """
    (x0, y0), (x1, y1) = here, there
    w = _CORRIDOR_WIDTH
    if y0 == y1:  # a branch along x: mouth corners in the rows beside the block, faces toward the block
        col, face = (x0 + w, FACE_W) if x1 > x0 else (x0 - 1, FACE_E)
        cells = [(y0 - 1, col), (y0 + w, col)]
    else:
        row, face = (y0 + w, FACE_S) if y1 > y0 else (y0 - 1, FACE_N)
        cells = [(row, x0 - 1), (row, x0 + w)]
    rows, cols = walls.shape
    for r, c in cells:
        if 0 <= r < rows and 0 <= c < cols and walls[r, c]:
            decor[r, c] |= face
