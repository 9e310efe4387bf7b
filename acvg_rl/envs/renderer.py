"""A first-person camera for a `FloorPlan`: vectorised numpy ray casting with textured walls and sprites."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from acvg_rl.envs.floor_plan import (DECOR_MARKER, DECOR_NONE, DECOR_POSTER, FACE_E, FACE_N, FACE_S, FACE_W,
                                     NUM_MATERIALS, POSTER, FloorPlan)

# Muted indoor wall colours (RGB); style = index % 3 picks bricks, stripes or panels.
_PALETTE = np.array([
    [0, 0, 0],  # 0: free (never drawn)
    [176, 92, 72], [120, 140, 168], [196, 186, 160], [104, 150, 112], [160, 120, 160], [200, 160, 100],
    [90, 110, 130], [170, 170, 176], [140, 96, 80], [110, 160, 160], [186, 136, 136], [130, 130, 90],
], dtype=np.float32)
assert len(_PALETTE) == NUM_MATERIALS + 1
_STYLE = np.arange(NUM_MATERIALS + 1) % 3
_POSTERS = np.array([[220, 60, 50], [40, 110, 210], [240, 240, 240], [30, 160, 80], [240, 150, 30],
                     [120, 50, 170]], dtype=np.float32)
_MARKER = np.array([250, 215, 0], dtype=np.float32)  # a bright yellow doorway: the junction cue
_MARKER_FRAME = np.array([60, 40, 20], dtype=np.float32)
_FLOOR = np.array([[118, 108, 96], [92, 84, 76]], dtype=np.float32)
_CEILING = np.array([[200, 200, 196], [255, 255, 236]], dtype=np.float32)


@dataclass
class RayHits:
    """Where each ray meets a wall. dist: metres along the ray; material: of the hit cell; decor: DECOR_* on
    the face hit; along: metres along that face (world y on x-faces, world x on y-faces); x_face: the face
    is normal to x; cell: (col, row) of the hit cell (outside the plan is wall)."""

    dist: np.ndarray
    material: np.ndarray
    decor: np.ndarray
    along: np.ndarray
    x_face: np.ndarray
    cell: np.ndarray


def cast_rays(plan: FloorPlan, x: float, y: float, dir_x: np.ndarray, dir_y: np.ndarray) -> RayHits:
    """Cast unit-direction rays from (x, y) metres to the first wall: a DDA over all grid lines at once.

    Instead of stepping cell by cell, every crossing of a vertical grid line (rays in the first half of the
    rows below) and of a horizontal one (second half, on the transposed grid) is computed in one
    [2 * rays, lines] array and the first wall found by argmax: a few dozen numpy calls, whatever the size.
    """
    grid = _RayGrid.of(plan)
    n = len(dir_x)
    p = np.array([x, y], dtype=np.float32) / np.float32(plan.cell_size)
    d = np.concatenate([dir_x, dir_y]).astype(np.float32)
    d = np.where(np.abs(d) < 1e-7, np.float32(1e-7), d)[:, None]
    d_other = np.concatenate([dir_y, dir_x]).astype(np.float32)[:, None]
    o, o_other = np.repeat(p, n)[:, None], np.repeat(p[::-1], n)[:, None]
    base, stride = grid.halves(n)
    forward = d > 0
    start = np.floor(o)
    # Crossing k is of grid line start + forward + sign(d) * k, at t = t0 + k / |d|; it enters the cell
    # start + sign(d) * (k + 1). Clipping t keeps far crossings' cells in the padding (never before a hit).
    t = (start + forward - o) / d + grid.k / np.abs(d)
    np.minimum(t, grid.t_max, out=t)
    main = (start.astype(np.intp) + base) + np.where(forward, 1, -1) * grid.k_next
    other = (o_other + np.float32(grid.pad) + t * d_other).astype(np.intp)  # >= 0, so truncation floors
    flat = main + other * stride
    first = grid.solid[flat].argmax(1)  # the padding guarantees a wall within the crossings cast
    ar = np.arange(2 * n)
    t_first, cell_first = t[ar, first], flat[ar, first]
    x_face = t_first[:n] <= t_first[n:]
    t_hit = np.where(x_face, t_first[:n], t_first[n:])
    cell = np.where(x_face, cell_first[:n], cell_first[n:])
    along = np.where(x_face, p[1] + t_hit * dir_y, p[0] + t_hit * dir_x) * np.float32(plan.cell_size)
    # A ray going +x meets a cell's west face, -x its east face; likewise +y south, -y north.
    face = np.where(x_face, np.where(dir_x > 0, FACE_W, FACE_E), np.where(dir_y > 0, FACE_S, FACE_N))
    bits = grid.decor[cell]
    decor = np.where(bits & face, DECOR_MARKER, np.where(bits & POSTER, DECOR_POSTER, DECOR_NONE))
    return RayHits(t_hit * np.float32(plan.cell_size), grid.material[cell], decor,
                   along.astype(np.float32), x_face, grid.cell[cell])


class _RayGrid:
    """A plan's walls padded with walls wide enough that no crossing cast can leave the array, in both
    orientations (x-major, then transposed) back to back, so one flat gather serves both halves of a cast.

    Built once per plan (cached by identity): a plan is treated as immutable once it has been cast into.
    """

    _cache: dict[int, tuple[FloorPlan, _RayGrid]] = {}

    def __init__(self, plan: FloorPlan) -> None:
        rows, cols = plan.walls.shape
        lines = max(rows, cols) + 1  # enough crossings to reach the padding from anywhere inside
        # Any first hit is within the plan's diagonal; t is clipped there, and the padding holds every cell
        # a crossing up to that distance can reach.
        self.t_max = np.float32(np.hypot(rows, cols) + 2)
        self.pad = pad = int(np.ceil(self.t_max)) + lines + 2
        material = np.pad(plan.walls, pad, constant_values=1)
        self.shape = material.shape

        def both(a: np.ndarray) -> np.ndarray:  # flat, in the x-major then the transposed order
            return np.concatenate([a.reshape(-1, *a.shape[2:]), a.swapaxes(0, 1).reshape(-1, *a.shape[2:])])

        self.material = both(material)
        self.solid = self.material > 0
        self.decor = both(np.pad(plan.decor, pad))
        rr, cc = np.mgrid[-pad:rows + pad, -pad:cols + pad]
        self.cell = both(np.stack([cc, rr], -1))  # (col, row) in the plan of each flat index
        self.k = np.arange(lines, dtype=np.float32)[None, :]
        self.k_next = np.arange(1, lines + 1)[None, :]
        self._halves: dict[int, tuple[np.ndarray, ...]] = {}

    @classmethod
    def of(cls, plan: FloorPlan) -> _RayGrid:
        entry = cls._cache.get(id(plan))
        if entry is None or entry[0] is not plan:  # holding the plan keeps its id from being reused
            if len(cls._cache) >= 32:
                cls._cache.clear()
            entry = cls._cache[id(plan)] = (plan, cls(plan))
        return entry[1]

    def halves(self, n: int) -> tuple[np.ndarray, ...]:
        """Per-row flat offset and stride of the cross coordinate, for n rays in each half."""
        if n not in self._halves:
            (r, c), p = self.shape, self.pad

            def col(a: float, b: float) -> np.ndarray:
                return np.repeat(np.array([a, b]), n)[:, None]

            self._halves[n] = (col(p, p + r * c), col(c, r))
        return self._halves[n]


@dataclass
class Sprite:
    """A pedestrian billboard: position (metres), walk phase (radians) and shirt/trousers/skin colours."""

    x: float
    y: float
    phase: float
    colours: np.ndarray  # float32 [3, 3]


_TEX_V, _TEX_U = 64, 32  # texels up a wall and across one cell face
_VARIANTS = 2 + len(_POSTERS)  # per material: plain, one per poster colour, marker doorway
_TILE = 16  # floor/ceiling texels per metre


def _wall_atlas() -> np.ndarray:
    """Every (material, decoration) face texture, RGB float32, flattened to [K * V * U, 3] for one gather.

    Patterns are in face units (u across a cell face, v up the wall) so the per-pixel work is a lookup.
    """
    v = (np.arange(_TEX_V, dtype=np.float32)[:, None] + 0.5) / _TEX_V  # 0 floor .. 1 top of the wall
    u = (np.arange(_TEX_U, dtype=np.float32)[None, :] + 0.5) / _TEX_U
    bricks = v * 8
    brick_u = u * 2 + 0.5 * (np.floor(bricks) % 2)
    patterns = [
        1 - 0.4 * (((bricks % 1) < 0.15) | ((brick_u % 1) < 0.08)),  # bricks
        1 - 0.25 * (((u * 2) % 1 < 0.5) | (np.abs(v - 0.375) < 0.025)),  # stripes and a dado rail
        1 - 0.45 * ((u < 0.06) | (np.abs(v - 0.75) < 0.02)),  # panels
    ]
    skirting = v < 0.06  # a dark floor line: shows the perspective of the floor edge
    poster = (np.abs(u - 0.5) < 0.3) & (v > 0.38) & (v < 0.75)
    poster_band = np.abs(v - 0.5) < 0.035
    door = (np.abs(u - 0.5) < 0.42) & (v < 0.83)
    door_frame = door & ((np.abs(u - 0.5) > 0.34) | (v > 0.77))
    atlas = np.zeros((NUM_MATERIALS + 1, _VARIANTS, _TEX_V, _TEX_U, 3), dtype=np.float32)
    for m in range(1, NUM_MATERIALS + 1):
        plain = _PALETTE[m] * np.where(skirting, 0.45, patterns[_STYLE[m]])[..., None]
        atlas[m, :] = plain
        for p, colour in enumerate(_POSTERS):
            atlas[m, 1 + p] = np.where(poster[..., None], np.where(poster_band[..., None], 40.0, colour), plain)
        atlas[m, -1] = np.where(door[..., None], np.where(door_frame[..., None], _MARKER_FRAME, _MARKER), plain)
    return atlas.reshape(-1, 3)


def _floor_ceiling_tiles() -> np.ndarray:
    """One metre of floor (0.5 m tiles with grout) and of ceiling (a light panel), [2 * T * T, 3] RGB."""
    i = (np.arange(_TILE)[:, None], np.arange(_TILE)[None, :])
    half = _TILE // 2
    checker = ((i[0] // half + i[1] // half) % 2).astype(np.intp)
    grout = ((i[0] % half) == 0) | ((i[1] % half) == 0)
    floor = np.where(grout[..., None], _FLOOR[1] * 0.8, _FLOOR[checker])
    light = (np.abs(i[0] + 0.5 - _TILE / 2) < _TILE * 0.16) & (np.abs(i[1] + 0.5 - _TILE / 2) < _TILE * 0.16)
    ceiling = _CEILING[light.astype(np.intp)]
    return np.concatenate([floor.reshape(-1, 3), ceiling.reshape(-1, 3)]).astype(np.float32)


_SHADES = 24  # distance-shading levels baked into the packed textures
_SHADE_LEVELS = np.linspace(0.3, 1.0, _SHADES, dtype=np.float32)
_ATLAS_STRIDE = (NUM_MATERIALS + 1) * _VARIANTS * _TEX_V * _TEX_U
_TILES_STRIDE = 2 * _TILE * _TILE


def _pack(rgb: np.ndarray) -> np.ndarray:
    """Float RGB [..., 3] -> one little-endian uint32 per texel (R, G, B, 255): one gather per pixel."""
    q = np.clip(np.rint(rgb), 0, 255).astype(np.uint32)
    return (q[..., 0] | (q[..., 1] << 8) | (q[..., 2] << 16) | np.uint32(255 << 24)).astype("<u4")


def _shade_index(factor: np.ndarray) -> np.ndarray:
    """The nearest baked shading level of a brightness factor in [0.3, 1]."""
    return np.rint((np.minimum(np.maximum(factor, 0.3), 1.0) - 0.3) * ((_SHADES - 1) / 0.7)).astype(np.intp)


@functools.cache
def _textures() -> tuple[np.ndarray, np.ndarray]:
    """The packed wall atlas and floor/ceiling tiles with every shading level baked in, [shade * texel]
    flattened, so lighting costs no per-pixel maths (about 20 MB, built once on first use)."""
    walls, tiles = _wall_atlas(), _floor_ceiling_tiles()
    atlas = np.empty((_SHADES, len(walls)), dtype="<u4")
    for i, level in enumerate(_SHADE_LEVELS):
        atlas[i] = _pack(walls * level)
    return atlas.ravel(), _pack(_SHADE_LEVELS[:, None, None] * tiles[None]).ravel()


class Renderer:
    """A pinhole camera at `camera_height` looking along the robot's heading, horizontal FOV `fov_deg`.

    Walls span 0..`wall_height`; pixels are square, so a non-square image keeps the horizontal FOV.
    """

    def __init__(self, image_size: tuple[int, int] = (64, 64), fov_deg: float = 80.0, camera_height: float = 0.3,
                 wall_height: float = 1.2, pedestrian_height: float = 1.1, pedestrian_width: float = 0.45) -> None:
        h, w = image_size
        if not (1 <= h <= 256 and 1 <= w <= 256):
            raise ValueError(f"image_size must be at most 256x256, got {image_size}")
        if not 10 <= fov_deg <= 170:
            raise ValueError(f"fov_deg must be in [10, 170], got {fov_deg}")
        if not 0 < camera_height < wall_height:
            raise ValueError(f"camera_height must be in (0, wall_height={wall_height}), got {camera_height}")
        self.height, self.width = h, w
        self.camera_height, self.wall_height = float(camera_height), float(wall_height)
        self.pedestrian_height, self.pedestrian_width = float(pedestrian_height), float(pedestrian_width)
        self.focal = np.float32((w / 2) / np.tan(np.radians(fov_deg) / 2))
        cols = np.arange(w, dtype=np.float32) + 0.5 - w / 2
        self.col_tan = -cols / self.focal  # tangent of each column's angle, left positive
        self.col_norm = np.sqrt(1 + self.col_tan ** 2)
        self.col_angle = np.arctan(self.col_tan)
        self.rows = np.arange(h, dtype=np.float32) + 0.5 - h / 2  # downward from the horizon
        # Floor and ceiling: each row sees its plane at one perpendicular depth whatever the pose, so the
        # depths, their fog and the lateral offsets are constants; a pose only shifts and rotates them.
        is_floor = self.rows > 0
        plane = np.where(is_floor, self.camera_height, self.wall_height - self.camera_height)
        # (An odd height has a row on the horizon: infinitely far, and always wall, so any finite depth do.)
        self._row_depth = (plane * self.focal / np.maximum(np.abs(self.rows), 0.5)).astype(np.float32)[:, None]
        self._row_lateral = self._row_depth * self.col_tan[None, :]
        fog = _shade_index(1.05 - 0.08 * self._row_depth * self.col_norm[None, :])
        self._plane_base = (fog * _TILES_STRIDE + np.where(is_floor, 0, _TILE * _TILE)[:, None]).astype(np.int32)
        self._rows_over_focal = (self.rows / self.focal)[:, None]

    def render(self, plan: FloorPlan, x: float, y: float, theta: float,
               sprites: Sequence[Sprite] = ()) -> tuple[np.ndarray, RayHits]:
        """The RGB uint8 [H, W, 3] view from pose (x, y, theta) and each column's wall hit."""
        c, s = np.float32(np.cos(theta)), np.float32(np.sin(theta))
        dir_x = (c - s * self.col_tan) / self.col_norm
        dir_y = (s + c * self.col_tan) / self.col_norm
        hits = cast_rays(plan, x, y, dir_x, dir_y)
        depth = (hits.dist / self.col_norm).astype(np.float32)  # perpendicular: no fish-eye

        # World height of each pixel on its column's wall plane; in 0..wall_height it is wall.
        hgt = self.camera_height - self._rows_over_focal * depth[None, :]
        is_wall = (hgt >= 0) & (hgt < self.wall_height)
        v = np.clip(hgt * (_TEX_V / self.wall_height), 0, _TEX_V - 1).astype(np.intp)
        u = ((hits.along * (_TEX_U / plan.cell_size)).astype(np.intp)) % _TEX_U
        variant = np.where(hits.decor == DECOR_POSTER,
                           1 + (hits.cell[:, 0] * 7 + hits.cell[:, 1] * 13) % len(_POSTERS),
                           np.where(hits.decor == DECOR_MARKER, _VARIANTS - 1, 0))
        column = (hits.material * _VARIANTS + variant) * (_TEX_V * _TEX_U) + u
        shade = _shade_index((1.1 - 0.09 * hits.dist) * np.where(hits.x_face, 1.0, 0.78))
        atlas, tiles = _textures()
        wall = atlas[(shade * _ATLAS_STRIDE + column)[None, :] + v * _TEX_U]

        wx = ((x + c * self._row_depth - s * self._row_lateral) * _TILE).astype(np.int32) & (_TILE - 1)
        wy = ((y + s * self._row_depth + c * self._row_lateral) * _TILE).astype(np.int32) & (_TILE - 1)
        image = np.where(is_wall, wall, tiles[self._plane_base + wy * _TILE + wx])
        for sprite in sorted(sprites, key=lambda p: -((p.x - x) * c + (p.y - y) * s)):
            self._draw_sprite(image, sprite, x, y, c, s, depth)
        rgb = np.ascontiguousarray(image.view(np.uint8).reshape(self.height, self.width, 4)[..., :3])
        return rgb, hits

    def _draw_sprite(self, image: np.ndarray, sprite: Sprite, x: float, y: float, c: np.float32, s: np.float32,
                     depth: np.ndarray) -> None:
        """Paint a billboard pedestrian, column by column behind the wall z-buffer `depth`."""
        rx, ry = sprite.x - x, sprite.y - y
        z = rx * c + ry * s
        if z < 0.15:
            return
        lateral = -rx * s + ry * c
        centre = self.width / 2 - self.focal * lateral / z
        half = self.focal * self.pedestrian_width / 2 / z
        c0, c1 = max(0, int(np.floor(centre - half))), min(self.width, int(np.ceil(centre + half)))
        top = self.height / 2 + (self.camera_height - self.pedestrian_height) * self.focal / z
        bottom = self.height / 2 + self.camera_height * self.focal / z
        r0, r1 = max(0, int(np.floor(top))), min(self.height, int(np.ceil(bottom)))
        if c0 >= c1 or r0 >= r1:
            return
        visible = z < depth[c0:c1]
        if not visible.any():  # wholly behind a wall
            return
        u = ((np.arange(c0, c1, dtype=np.float32) + 0.5 - centre) / (2 * half))[None, :]  # -0.5..0.5
        v = self.camera_height - (np.arange(r0, r1, dtype=np.float32) + 0.5 - self.height / 2) * z / self.focal
        v = (v / self.pedestrian_height)[:, None]  # 0 at the feet, 1 at the top of the head
        swing = (0.07 * math.sin(sprite.phase)) * np.maximum(0.0, 1.0 - v / 0.48)  # legs swing from the hip
        legs = (v < 0.48) & ((np.abs(u - 0.11 - swing) < 0.075) | (np.abs(u + 0.11 + swing) < 0.075))
        torso = (np.abs(u) < 0.3) & (v >= 0.47) & (v < 0.81)
        head = (u / 0.13) ** 2 + ((v - 0.9) / 0.085) ** 2 < 1
        part = np.where(head, 3, np.where(torso, 2, np.where(legs, 1, 0)))
        shade = min(1.0, max(0.3, 1.1 - 0.09 * z))
        colours = _pack(np.concatenate([[[0, 0, 0]], sprite.colours[[1, 0, 2]]]) * shade)
        patch = image[r0:r1, c0:c1]  # packed uint32 pixels
        patch[...] = np.where((part > 0) & visible[None, :], colours[part], patch)
