"""Small helpers to build static PyBullet scenes: boxes, cylinders, prisms and a furnished room.

All bodies are static (mass 0). Every call takes the PyBullet client id explicitly, so several
worlds can live in one process.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pybullet as p

Colour = tuple[float, float, float, float]


def static_box(client: int, half_extents: Sequence[float], position: Sequence[float], colour: Colour,
               yaw: float = 0.0, collide: bool = True) -> int:
    """A fixed box centred at `position`; returns the body id."""
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(colour),
                                 physicsClientId=client)
    collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=client) if collide else -1
    return p.createMultiBody(0, collision, visual, basePosition=list(position),
                             baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=client)


def static_cylinder(client: int, radius: float, length: float, position: Sequence[float], colour: Colour,
                    collide: bool = True) -> int:
    """A fixed upright cylinder centred at `position`."""
    visual = p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=length, rgbaColor=list(colour),
                                 physicsClientId=client)
    collision = (p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=length, physicsClientId=client)
                 if collide else -1)
    return p.createMultiBody(0, collision, visual, basePosition=list(position), physicsClientId=client)


def prism_mesh(polygon_yz: Sequence[Sequence[float]], thickness: float) -> tuple[list, list, list]:
    """Vertices, triangle indices and normals of a convex polygon in the y-z plane extruded along x.

    The polygon lies at x in [-thickness/2, thickness/2]. Every face has its own vertices so the
    renderer shades it flat. Triangles wind counter-clockwise around the outward normal:
    TinyRenderer culls back faces, so the other winding would be invisible.
    """
    polygon = np.asarray(polygon_yz, dtype=float)
    if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
        raise ValueError("polygon_yz must be at least 3 (y, z) points")
    if thickness <= 0:
        raise ValueError("thickness must be positive")
    half = thickness / 2.0
    vertices: list[list[float]] = []
    normals: list[list[float]] = []
    indices: list[int] = []

    def face(points: list[np.ndarray], normal: np.ndarray) -> None:
        winding = np.cross(points[1] - points[0], points[2] - points[0])
        if np.dot(winding, normal) < 0:
            points = points[::-1]
        base = len(vertices)
        for point in points:
            vertices.append([float(v) for v in point])
            normals.append([float(v) for v in normal])
        for k in range(1, len(points) - 1):
            indices.extend((base, base + k, base + k + 1))

    front = [np.array((-half, y, z)) for y, z in polygon]
    back = [np.array((half, y, z)) for y, z in polygon]
    face(front, np.array((-1.0, 0.0, 0.0)))
    face(back, np.array((1.0, 0.0, 0.0)))
    centre = polygon.mean(axis=0)
    for k in range(len(polygon)):
        j = (k + 1) % len(polygon)
        edge = polygon[j] - polygon[k]
        outward = np.array((edge[1], -edge[0]))
        if np.dot(outward, polygon[k] - centre) < 0:
            outward = -outward
        outward /= np.linalg.norm(outward)
        face([front[k], front[j], back[j], back[k]], np.array((0.0, outward[0], outward[1])))
    return vertices, indices, normals


def static_prism(client: int, polygon_yz: Sequence[Sequence[float]], thickness: float,
                 position: Sequence[float], colour: Colour) -> int:
    """A fixed, visual-only prism (see `prism_mesh`) placed at `position`."""
    vertices, indices, normals = prism_mesh(polygon_yz, thickness)
    visual = p.createVisualShape(p.GEOM_MESH, vertices=vertices, indices=indices, normals=normals,
                                 rgbaColor=list(colour), physicsClientId=client)
    return p.createMultiBody(0, -1, visual, basePosition=list(position), physicsClientId=client)


def room(client: int, x_range: tuple[float, float], y_range: tuple[float, float], height: float = 2.2,
         floor_colour: Colour = (0.72, 0.62, 0.47, 1.0), wall_colour: Colour = (0.86, 0.84, 0.76, 1.0)) -> list[int]:
    """Floor (with collision) and four walls enclosing x_range x y_range; returns body ids."""
    (x0, x1), (y0, y1) = x_range, y_range
    if not (x0 < x1 and y0 < y1):
        raise ValueError("room ranges must be increasing")
    cx, cy, sx, sy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    wall = 0.05
    bodies = [static_box(client, (sx + wall, sy + wall, 0.01), (cx, cy, -0.01), floor_colour)]
    bodies.append(static_box(client, (wall, sy, height / 2), (x1 + wall, cy, height / 2), wall_colour))
    bodies.append(static_box(client, (wall, sy, height / 2), (x0 - wall, cy, height / 2), wall_colour))
    bodies.append(static_box(client, (sx, wall, height / 2), (cx, y1 + wall, height / 2), wall_colour))
    bodies.append(static_box(client, (sx, wall, height / 2), (cx, y0 - wall, height / 2), wall_colour))
    return bodies
