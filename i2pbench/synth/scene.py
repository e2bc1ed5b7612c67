"""Procedural scenes: textured triangle meshes with object ids, ready for ray casting.

Two builders: `build_room` (an indoor box room: floor, ceiling and four walls, each its own object, plus
boxes, cylinders and spheres standing on the floor or on each other) and `build_street` (a road along
+x with sidewalks, building facades, poles, trees and parked cars as boxes). World frame: z up,
metres. Object ids are 1.. in build order (0 is reserved for "no surface hit").
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .config import SynthConfig
from .textures import Texture, hsv, random_texture

Mesh = tuple[np.ndarray, np.ndarray]  # (V,3) float vertices, (F,3) int triangles


@dataclass
class SceneObject:
    """One object: its id, kind, texture and one or more meshes (all carrying this id)."""

    id: int
    name: str
    kind: str
    texture: Texture
    meshes: list[Mesh] = field(default_factory=list)
    reflectivity: float = 0.5  # LiDAR return strength factor

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (min, max) of the object's vertices."""
        vertices = np.concatenate([v for v, _ in self.meshes])
        return vertices.min(axis=0), vertices.max(axis=0)

    def describe(self) -> dict:
        """A JSON-friendly record (for synth.json)."""
        lo, hi = self.bounds()
        return {
            "id": self.id,
            "name": self.name,
            "kind": self.kind,
            "pattern": self.texture.pattern,
            "colors": [[round(255 * c) for c in rgb] for rgb in self.texture.colors],
            "bounds_min": [round(float(x), 4) for x in lo],
            "bounds_max": [round(float(x), 4) for x in hi],
        }


# --- mesh builders -------------------------------------------------------------------------------


def quad(corners: np.ndarray) -> Mesh:
    """Two triangles spanning four corners given in order around the quad."""
    return np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]])


def box(center: np.ndarray, size: np.ndarray, yaw: float = 0.0) -> Mesh:
    """A box of `size` (x, y, z extents) centred at `center`, rotated by `yaw` about z."""
    signs = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    vertices = (signs * np.asarray(size)) @ R.T + np.asarray(center)
    faces = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )
    return vertices, faces


def cylinder(base: np.ndarray, radius: float, height: float, segments: int = 40) -> Mesh:
    """A closed vertical cylinder standing on `base` (bottom centre)."""
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(segments)], axis=1)
    vertices = np.concatenate([ring, ring + [0, 0, height], [[0, 0, 0], [0, 0, height]]]) + np.asarray(base)
    k = np.arange(segments)
    n = (k + 1) % segments
    side = np.concatenate([np.stack([k, n, n + segments], 1), np.stack([k, n + segments, k + segments], 1)])
    bottom = np.stack([np.full(segments, 2 * segments), n, k], 1)
    top = np.stack([np.full(segments, 2 * segments + 1), k + segments, n + segments], 1)
    return vertices, np.concatenate([side, bottom, top])


def sphere(center: np.ndarray, radius: float, rings: int = 20, sectors: int = 40) -> Mesh:
    """A UV sphere."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, sectors, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    vertices = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(rings), np.arange(sectors), indexing="ij")
    a = i * sectors + j
    b = i * sectors + (j + 1) % sectors
    faces = np.concatenate([np.stack([a, a + sectors, b], -1).reshape(-1, 3), np.stack([b, a + sectors, b + sectors], -1).reshape(-1, 3)])
    return vertices * radius + np.asarray(center), faces


# --- the scene -----------------------------------------------------------------------------------


class SynthScene:
    """Objects plus an Open3D ray-casting structure mapping each hit triangle to its object id."""

    def __init__(self, objects: list[SceneObject], sky: bool = False):
        import open3d as o3d

        self.objects = objects
        self.sky = sky
        self._by_id = {obj.id: obj for obj in objects}
        self._raycaster = o3d.t.geometry.RaycastingScene()
        geometry_to_object = []
        for obj in objects:
            for vertices, faces in obj.meshes:
                gid = self._raycaster.add_triangles(
                    o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                    o3d.core.Tensor(np.ascontiguousarray(faces, np.uint32)),
                )
                geometry_to_object.append((gid, obj.id))
        self._object_of_geometry = np.zeros(max(g for g, _ in geometry_to_object) + 1, np.uint16)
        for gid, oid in geometry_to_object:
            self._object_of_geometry[gid] = oid
        self._reflectivity = np.zeros(max(self._by_id) + 1, np.float32)  # index 0: no surface
        for obj in objects:
            self._reflectivity[obj.id] = obj.reflectivity

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray parameter t of the first hit (inf if none; hit = origin + t * direction), the object id
        (0 if none) and the hit triangle's unit normal, for (N,3) rays."""
        import open3d as o3d

        rays = np.concatenate([np.broadcast_to(origins, directions.shape), directions], axis=1).astype(np.float32)
        result = self._raycaster.cast_rays(o3d.core.Tensor(rays))
        t = result["t_hit"].numpy()
        hit = np.isfinite(t)
        ids = np.zeros(len(t), np.uint16)
        ids[hit] = self._object_of_geometry[result["geometry_ids"].numpy()[hit]]
        return t, ids, result["primitive_normals"].numpy()

    def colour(self, points: np.ndarray, normals: np.ndarray, ids: np.ndarray, directions: np.ndarray, ambient: float) -> np.ndarray:
        """(N,3) uint8 RGB: each hit's texture colour, shaded by the incidence angle; sky or black for misses."""
        rgb = np.zeros((len(ids), 3), np.float32)
        order = np.argsort(ids, kind="stable")
        starts = np.searchsorted(ids[order], np.arange(int(ids.max(initial=0)) + 2))
        for oid in range(1, len(starts) - 1):
            rows = order[starts[oid] : starts[oid + 1]]
            if len(rows):
                rgb[rows] = self._by_id[oid].texture.colour(points[rows])
        cosine = incidence_cosine(normals, directions)
        rgb *= (ambient + (1 - ambient) * cosine)[:, None]
        if self.sky:
            miss = order[: starts[1]]
            up = np.clip(directions[miss, 2] / np.linalg.norm(directions[miss], axis=1), 0, 1)[:, None]
            rgb[miss] = (1 - up) * np.array([0.85, 0.9, 0.95], np.float32) + up * np.array([0.45, 0.62, 0.88], np.float32)
        return (rgb * 255 + 0.5).astype(np.uint8)

    def reflectance(self, ids: np.ndarray, normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """LiDAR reflectance in [0, 1]: object reflectivity times the cosine of the incidence angle."""
        cosine = incidence_cosine(normals, directions)
        return np.clip(self._reflectivity[ids] * (0.3 + 0.7 * cosine), 0, 0.99).astype(np.float32)

    def describe(self) -> list[dict]:
        """JSON-friendly records of every object."""
        return [obj.describe() for obj in self.objects]


def incidence_cosine(normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """|cos| of the angle between each surface normal and its (not necessarily unit) ray direction."""
    dot = np.einsum("ij,ij->i", normals, directions)
    return np.abs(dot) / np.sqrt(np.einsum("ij,ij->i", directions, directions))


# --- indoor room ---------------------------------------------------------------------------------


def build_room(rng: np.random.Generator, config: SynthConfig) -> tuple[SynthScene, np.ndarray]:
    """A textured box room with objects; returns the scene and the room centre at camera height."""
    W, D, H = rng.uniform(config.room_size_min, config.room_size_max)
    objects: list[SceneObject] = []

    def add(name: str, kind: str, texture: Texture, meshes: list[Mesh]) -> None:
        objects.append(SceneObject(len(objects) + 1, name, kind, texture, meshes))

    add("floor", "floor", random_texture(rng, rng.uniform(0.05, 0.12), (0.3, 0.5), (0.45, 0.6), ("checker", "stripes"), (0.3, 0.6), 0.3),
        [quad([[0, 0, 0], [W, 0, 0], [W, D, 0], [0, D, 0]])])
    add("ceiling", "ceiling", random_texture(rng, rng.uniform(0, 1), (0.02, 0.08), (0.85, 0.95), ("waves",), (0.5, 1.0), 0.12),
        [quad([[0, 0, H], [0, D, H], [W, D, H], [W, 0, H]])])
    wall_hue = rng.uniform(0, 1)
    walls = {
        "wall_west": [[0, 0, 0], [0, D, 0], [0, D, H], [0, 0, H]],
        "wall_east": [[W, 0, 0], [W, 0, H], [W, D, H], [W, D, 0]],
        "wall_south": [[0, 0, 0], [0, 0, H], [W, 0, H], [W, 0, 0]],
        "wall_north": [[0, D, 0], [W, D, 0], [W, D, H], [0, D, H]],
    }
    for k, (name, corners) in enumerate(walls.items()):
        texture = random_texture(rng, wall_hue + 0.09 * k, (0.12, 0.3), (0.65, 0.85), ("stripes", "waves", "checker"), (0.3, 0.8), 0.2)
        add(name, "wall", texture, [quad(corners)])

    centre = np.array([W / 2, D / 2])
    placed: list[tuple[np.ndarray, float, float, str]] = []  # (xy, footprint radius, top height, kind)
    hue0 = rng.uniform(0, 1)
    count = int(rng.integers(config.objects_min, config.objects_max + 1))
    for k in range(count):
        hue = hue0 + 0.618034 * k
        texture = random_texture(rng, hue, (0.55, 0.9), (0.65, 0.95))
        kind = str(rng.choice(["box", "box", "cylinder", "sphere"]))
        stack_on = [j for j, p in enumerate(placed) if p[3] == "box" and p[1] > 0.3]
        if kind == "sphere" and stack_on and rng.uniform() < 0.5:
            j = stack_on[int(rng.integers(len(stack_on)))]
            xy, radius, top, _ = placed[j]
            r = float(rng.uniform(0.12, 0.5 * radius))
            add(f"sphere_{k}", "sphere", texture, [sphere(np.r_[xy, top + r], r)])
            placed[j] = (xy, radius, top + 2 * r, "sphere")  # nothing else goes on top of it
            continue
        if kind == "box":
            size = rng.uniform([0.3, 0.3, 0.3], [1.0, 1.0, 1.1])
            radius = float(np.hypot(size[0], size[1]) / 2)
        elif kind == "cylinder":
            r, height = rng.uniform(0.12, 0.35), rng.uniform(0.4, 1.4)
            radius = float(r)
        else:
            r = float(rng.uniform(0.15, 0.35))
            radius = r
        xy = _free_spot(rng, radius, W, D, centre, config.object_clearance_m, placed)
        if xy is None:
            continue
        if kind == "box":
            mesh = box(np.r_[xy, size[2] / 2], size, float(rng.uniform(0, np.pi)))
            top = float(size[2])
        elif kind == "cylinder":
            mesh = cylinder(np.r_[xy, 0.0], r, height)
            top = float(height)
        else:
            mesh = sphere(np.r_[xy, r], r)
            top = 2 * r
        add(f"{kind}_{k}", kind, texture, [mesh])
        placed.append((xy, radius, top, kind))
    return SynthScene(objects), np.r_[centre, config.camera_height_m]


def _free_spot(rng, radius, W, D, centre, clearance, placed, tries: int = 200) -> np.ndarray | None:
    """A floor position for a footprint of `radius` inside the walls, outside the camera zone and
    clear of the placed objects; None when none is found."""
    margin = radius + 0.05
    for _ in range(tries):
        xy = rng.uniform([margin, margin], [W - margin, D - margin])
        if np.linalg.norm(xy - centre) < clearance + radius:
            continue
        if all(np.linalg.norm(xy - p[0]) > radius + p[1] + 0.08 for p in placed):
            return xy
    return None


# --- street --------------------------------------------------------------------------------------

ROAD_HALF_WIDTH = 4.5
SIDEWALK_WIDTH = 2.5


def build_street(rng: np.random.Generator, config: SynthConfig, length_m: float) -> SynthScene:
    """A straight street along +x from -margin to length + margin: road, sidewalks, ground, buildings
    on both sides, poles, trees and parked cars."""
    x0, x1 = -config.street_margin_m / 3, length_m + config.street_margin_m
    objects: list[SceneObject] = []

    def add(name: str, kind: str, texture: Texture, meshes: list[Mesh], reflectivity: float) -> None:
        texture = replace(texture, speckle_cell=0.05)  # coarser detail: street surfaces are seen from metres away
        objects.append(SceneObject(len(objects) + 1, name, kind, texture, meshes, reflectivity))

    hw, sw = ROAD_HALF_WIDTH, SIDEWALK_WIDTH
    road = Texture("road", (hsv(0, 0, 0.32), hsv(0, 0, 0.92)), 6.0, speckle=0.15, detail_seed=int(rng.integers(1 << 30)), road_half_width=hw)
    add("road", "road", road, [quad([[x0, -hw, 0], [x1, -hw, 0], [x1, hw, 0], [x0, hw, 0]])], 0.35)
    ground = random_texture(rng, rng.uniform(0.2, 0.35), (0.3, 0.5), (0.35, 0.5), ("waves",), (1.0, 3.0), 0.3)
    add("ground", "ground", ground, [quad([[x0, -80, -0.02], [x1, -80, -0.02], [x1, 80, -0.02], [x0, 80, -0.02]])], 0.4)
    for side, sign in (("left", 1), ("right", -1)):
        curb = random_texture(rng, 0.08, (0.05, 0.12), (0.6, 0.75), ("checker",), (0.5, 0.8), 0.15)
        add(f"sidewalk_{side}", "sidewalk", curb, [box([(x0 + x1) / 2, sign * (hw + sw / 2), 0.075], [x1 - x0, sw, 0.15])], 0.45)
    for side, sign in (("left", 1), ("right", -1)):
        x = x0
        while x < x1:
            length, depth = rng.uniform(8, 20), rng.uniform(8, 14)
            height, setback = rng.uniform(6, 18), rng.uniform(0.5, 3.0)
            texture = random_texture(rng, rng.uniform(0, 1), (0.15, 0.45), (0.5, 0.85), ("windows",), (2.2, 3.0), 0.5)
            texture = replace(texture, colors=(texture.colors[0], hsv(0.6, 0.3, 0.25)), direction=(1.0, 0.0, 0.0), speckle=0.06)
            y = sign * (hw + sw + setback + depth / 2)
            add(f"building_{side}_{len(objects)}", "building", texture, [box([x + length / 2, y, height / 2], [length, depth, height])], 0.3)
            x += length + rng.uniform(0, 5)
    n_poles = int(round(config.poles_per_100m * (x1 - x0) / 100))
    for k in range(n_poles):
        sign = 1 if k % 2 else -1
        x, height = rng.uniform(x0, x1), rng.uniform(5, 8)
        texture = random_texture(rng, rng.uniform(0, 1), (0.0, 0.1), (0.55, 0.7), ("stripes",), (0.3, 0.5), 0.3)
        if rng.uniform() < 0.5:
            add(f"pole_{k}", "pole", texture, [cylinder([x, sign * (hw + 0.6), 0.15], 0.1, height, 16)], 0.6)
        else:
            leaves = random_texture(rng, rng.uniform(0.22, 0.38), (0.5, 0.8), (0.35, 0.6), ("waves",), (0.3, 0.6), 0.35)
            trunk_h, crown = rng.uniform(2.0, 3.0), rng.uniform(1.2, 2.0)
            meshes = [cylinder([x, sign * (hw + 1.2), 0.15], 0.18, trunk_h, 16), sphere([x, sign * (hw + 1.2), 0.15 + trunk_h + 0.7 * crown], crown, 12, 24)]
            add(f"tree_{k}", "tree", leaves, meshes, 0.25)
    n_cars = int(round(config.cars_per_100m * (x1 - x0) / 100))
    parked: list[tuple[int, float]] = []
    for k in range(n_cars):
        sign = 1 if rng.uniform() < 0.5 else -1
        x, yaw = rng.uniform(x0, x1), rng.normal(0, 0.05)
        if any(s == sign and abs(x - px) < 5.5 for s, px in parked):
            continue
        parked.append((sign, x))
        y = sign * (hw - 1.1)
        paint = random_texture(rng, rng.uniform(0, 1), (0.5, 0.9), (0.5, 0.9), ("waves", "stripes"), (0.4, 0.8), 0.2)
        body = box([x, y, 0.65], [4.2, 1.8, 0.8], yaw)
        cabin = box([x - 0.3 * np.cos(yaw), y - 0.3 * np.sin(yaw), 1.3], [2.2, 1.6, 0.5], yaw)
        add(f"car_{k}", "car", paint, [body, cabin], 0.7)
    return SynthScene(objects, sky=True)
