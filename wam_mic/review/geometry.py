"""A MuJoCo model's visible geoms as Rerun archetypes, one entity per geom in its body's frame."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr

VISIBLE_GROUPS = (0, 1, 2)
"""Geom groups drawn, as MuJoCo's own viewer does by default; groups 3-5 hold collision
proxies (the WAM's group 3 doubles every visual geom)."""

_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
"""MuJoCo's default geom rgba: a geom that keeps it and has a material takes the material's."""


@dataclass(frozen=True)
class GeomEntity:
    """One visible geom: where it is logged and what is logged there."""

    geom_id: int
    body_id: int
    path: str
    """Entity path, relative to its body's entity."""
    pose: rr.Transform3D
    """The geom's pose in its body's frame (MuJoCo ``geom_pos``, ``geom_quat``)."""
    shape: rr.AsComponents
    """The primitive or mesh, in the geom's frame."""


def entity_name(name: str, fallback: str) -> str:
    """A readable, slash-free entity path part for a MuJoCo element ``name``.

    MuJoCo names from ``dm_control.mjcf`` carry a namespace (``wam/link1``) and unnamed elements
    get ``//unnamed_geom_3``; Rerun would read a slash as a level of the entity tree, which for
    body frames would compose transforms twice, so namespaces are joined with ``_`` and
    unnamed elements take ``fallback``.
    """
    if not name or "unnamed" in name:
        return fallback
    return name.strip("/").replace("/", "_") or fallback


def body_entity(model: mujoco.MjModel, body_id: int) -> str:
    """Entity name of body ``body_id`` (``wam_link1``, ``bag``, ``world``, ...)."""
    return entity_name(model.body(body_id).name, f"body{body_id}")


def moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Mask of the bodies that can move, shape (nbody,): a joint or a mocap body on their chain."""
    moving = np.zeros(model.nbody, dtype=bool)
    for b in range(1, model.nbody):  # parents come before children in MuJoCo's body order
        own = model.body_jntnum[b] > 0 or model.body_mocapid[b] >= 0
        moving[b] = own or moving[model.body_parentid[b]]
    return moving


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """Colour of a geom as MuJoCo draws it, shape (4,), each in [0, 1].

    The geom's own ``rgba`` unless it is the default and a material is set; a textured
    material contributes its texture's mean colour (Rerun gets no texture coordinates for
    primitives, so the mean is the closest flat colour).
    """
    rgba = model.geom_rgba[geom_id].astype(np.float32)
    material = model.geom_matid[geom_id]
    if material < 0 or not np.allclose(rgba, _DEFAULT_RGBA):
        return rgba
    rgba = model.mat_rgba[material].astype(np.float32).copy()
    textures = model.mat_texid[material]
    texture = next((int(t) for t in textures if t >= 0), -1)
    if texture >= 0:
        rgba[:3] *= _texture_mean(model, texture)
    return rgba


def _texture_mean(model: mujoco.MjModel, texture: int) -> np.ndarray:
    """Mean RGB of a texture, shape (3,), in [0, 1]."""
    channels = int(model.tex_nchannel[texture])
    size = int(model.tex_width[texture] * model.tex_height[texture] * channels)
    start = int(model.tex_adr[texture])
    pixels = model.tex_data[start : start + size].reshape(-1, channels)
    return pixels[:, :3].mean(axis=0) / 255.0


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh, shape (V, 3), unit length.

    Args:
        vertices: shape (V, 3), [m].
        faces: shape (F, 3), vertex indices, counter-clockwise seen from outside.
    """
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    face_normals = np.cross(b - a, c - a)  # length = twice the area: the weight
    normals = np.zeros_like(vertices)
    for i in range(3):
        np.add.at(normals, faces[:, i], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(length > 0.0, length, 1.0)


def geom_shape(model: mujoco.MjModel, geom_id: int) -> rr.AsComponents | None:
    """The Rerun archetype of one geom in its own frame, or ``None`` for types not drawn.

    Sizes follow MuJoCo's conventions (half-sizes, radius and half-length); capsules and
    cylinders lie along the geom's z axis, centred on its origin, as in MuJoCo.
    """
    kind = mujoco.mjtGeom(model.geom_type[geom_id])
    size = model.geom_size[geom_id]
    color = geom_rgba(model, geom_id)
    solid = rr.components.FillMode.Solid
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode=solid)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(
            lengths=[2.0 * size[1]], radii=[size[0]], colors=[color], fill_mode=solid
        )
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # Rerun's capsule runs from its origin along +z; MuJoCo's is centred.
        return rr.Capsules3D(
            lengths=[2.0 * size[1]],
            radii=[size[0]],
            translations=[[0.0, 0.0, -size[1]]],
            colors=[color],
            fill_mode=solid,
        )
    if kind == mujoco.mjtGeom.mjGEOM_PLANE:
        # A finite plane of half-extents size[0], size[1]; MuJoCo's "infinite" (0) planes
        # are drawn 10 m wide.
        hx, hy = (float(s) if s > 0 else 5.0 for s in size[:2])
        corners = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return rr.Mesh3D(
            vertex_positions=corners,
            triangle_indices=[[0, 1, 2], [0, 2, 3]],
            vertex_normals=np.tile([0.0, 0.0, 1.0], (4, 1)),
            albedo_factor=color,
        )
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom_id]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        vertices = model.mesh_vert[v0 : v0 + nv].astype(np.float32)
        faces = model.mesh_face[f0 : f0 + nf].astype(np.uint32)
        return rr.Mesh3D(
            vertex_positions=vertices,
            triangle_indices=faces,
            vertex_normals=vertex_normals(vertices, faces.astype(np.intp)).astype(np.float32),
            albedo_factor=color,
        )
    return None  # heightfields, SDFs: not in the scenes wam_mic builds


def visible_geoms(model: mujoco.MjModel) -> list[GeomEntity]:
    """Every geom MuJoCo's viewer would draw by default (groups 0-2, alpha > 0)."""
    out = []
    for g in range(model.ngeom):
        if model.geom_group[g] not in VISIBLE_GROUPS or geom_rgba(model, g)[3] <= 0.0:
            continue
        shape = geom_shape(model, g)
        if shape is None:
            continue
        w, x, y, z = model.geom_quat[g]
        out.append(
            GeomEntity(
                geom_id=g,
                body_id=int(model.geom_bodyid[g]),
                path=entity_name(model.geom(g).name, f"geom{g}"),
                pose=rr.Transform3D(
                    translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=[x, y, z, w])
                ),
                shape=shape,
            )
        )
    return out
