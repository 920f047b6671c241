"""What the viewer draws of a robot: triangle meshes ("parts") and their world poses for a batch of
configurations. numpy and Pinocchio only (no viser), so it is testable without the viewer extra.

Parts come from the URDF's visual geometry (Pinocchio's `buildGeomFromUrdf`, meshes read by coal, already
scaled), and, for every chain joint whose link has no visual geometry (a URDF without meshes, a model given
without its URDF, the composites' 2-joint wrist), a capsule from that joint to the next one (or to the tip).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["Part", "RobotGeometry", "package_dirs_for", "box_mesh", "cylinder_mesh", "sphere_mesh", "capsule_mesh"]


@dataclass
class Part:
    """One mesh of the robot.

    Attributes:
        name: unique label (the geometry object's name, or `capsule:<joint>`).
        vertices: (V,3) float32 in the part's own frame; faces: (F,3) uint32.
        joint: the Pinocchio joint id the part moves with (0: fixed to the world).
        chain_index: index in the chain of the joint that moves this part directly, or -1.
        capsule: None for a mesh; else `(a_kind, a_id, b_kind, b_id)` naming the segment's end points
            ("joint" or "frame" with its id), drawn as a capsule between them.
        moving: whether a chain joint moves it (the ghosts draw only these).
        geom_index: meshes: the index of the geometry object in the visual `GeometryModel`.
        length: capsules: the segment's length in the reference configuration.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    joint: int
    chain_index: int = -1
    capsule: Optional[tuple] = None
    moving: bool = True
    geom_index: int = -1
    length: float = 0.0


# primitive meshes --------------------------------------------------------------------------------------
def box_mesh(size: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """A box centred at the origin with edge lengths `size`."""
    h = 0.5 * np.asarray(size, dtype=np.float64)
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * h
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.uint32)
    return v.astype(np.float32), f


def _revolve(profile_r: np.ndarray, profile_z: np.ndarray, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """A surface of revolution about z from a profile (r, z) running bottom to top (r=0 at closed ends)."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rings = len(profile_r)
    v = np.stack([np.outer(profile_r, np.cos(a)), np.outer(profile_r, np.sin(a)),
                  np.repeat(profile_z[:, None], segments, axis=1)], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(rings - 1):
        for j in range(segments):
            k, kn = i * segments + j, i * segments + (j + 1) % segments
            faces += [[k, kn, kn + segments], [k, kn + segments, k + segments]]
    return v.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def cylinder_mesh(radius: float, length: float, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder about z, centred at the origin."""
    h = 0.5 * length
    return _revolve(np.array([0.0, radius, radius, 0.0]), np.array([-h, -h, h, h]), segments)


def sphere_mesh(radius: float, segments: int = 24, rings: int = 12) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(-np.pi / 2, np.pi / 2, rings + 1)
    return _revolve(radius * np.cos(t), radius * np.sin(t), segments)


def capsule_mesh(radius: float, length: float, segments: int = 24, rings: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """A capsule about z: a cylinder of `length` between its two hemispherical caps' centres, centred at 0."""
    t = np.linspace(0, np.pi / 2, rings + 1)
    h = 0.5 * length
    r = np.concatenate([radius * np.sin(t), radius * np.cos(t)])
    z = np.concatenate([-h - radius * np.cos(t), h + radius * np.sin(t)])
    return _revolve(r, z, segments)


def _mesh_of(geometry) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(vertices, faces) of a coal geometry: BVH meshes and the common primitives; None for others."""
    name = type(geometry).__name__
    if hasattr(geometry, "num_tris") and hasattr(geometry, "vertices"):
        v = np.asarray(geometry.vertices(), dtype=np.float32).reshape(-1, 3)
        f = np.empty((geometry.num_tris, 3), dtype=np.uint32)
        for i in range(geometry.num_tris):
            t = geometry.tri_indices(i)
            f[i] = (t[0], t[1], t[2])
        return v, f
    if name == "Box":
        return box_mesh(2 * np.asarray(geometry.halfSide))
    if name == "Cylinder":
        return cylinder_mesh(geometry.radius, 2 * geometry.halfLength)
    if name == "Capsule":
        return capsule_mesh(geometry.radius, 2 * geometry.halfLength)
    if name == "Sphere":
        return sphere_mesh(geometry.radius)
    if hasattr(geometry, "points") and hasattr(geometry, "num_points"):  # a convex hull
        log.info("morphik.viewer: convex geometry drawn as its points' bounding box")
        p = np.asarray(geometry.points())
        lo, hi = p.min(0), p.max(0)
        v, f = box_mesh(hi - lo)
        return v + (0.5 * (lo + hi)).astype(np.float32), f
    return None


def package_dirs_for(urdf_path: Optional[str]) -> list[str]:
    """Folders where `package://NAME/...` URIs of `urdf_path` may resolve: example-robot-data's share folder
    (its URDFs say `package://example-robot-data/robots/...`), the URDF's ancestors, and $ROS_PACKAGE_PATH."""
    dirs = []
    try:
        from ..robots.real import example_robot_data_dir

        erd = example_robot_data_dir()
        dirs += [str(erd.parent.parent), str(erd)]
    except Exception:  # noqa: BLE001  (no example-robot-data: nothing to add)
        pass
    if urdf_path:
        p = Path(urdf_path).resolve().parent
        for _ in range(4):
            dirs.append(str(p))
            p = p.parent
    dirs += [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    return list(dict.fromkeys(d for d in dirs if os.path.isdir(d)))


def _descendant_joints(model, joint_ids: Sequence[int]) -> set:
    """The given joints and every joint below them in the kinematic tree."""
    out = set(joint_ids)
    for j in range(1, model.njoints):
        k = j
        while k > 0 and k not in out:
            k = model.parents[k]
        if k in out:
            out.add(j)
    return out


class RobotGeometry:
    """The robot's parts and their world poses.

    Args:
        model: the full `pinocchio.Model`.
        urdf_path: its URDF (for the visual meshes); None draws capsules only.
        chain_joints: Pinocchio joint ids of the chain joints, base to tip.
        tip_frame: Pinocchio frame id of the tool frame (the last capsule ends there).
        reach: a length scale of the robot (capsule radius, marker sizes).
        q_ref: the configuration the capsules are measured in (default: neutral).
        meshes: False draws capsules only.
        detail: meshes are simplified to about `reach * detail` (`cluster_decimate`); 0 keeps them whole.
    """

    def __init__(self, model, urdf_path: Optional[str], chain_joints: Sequence[int], tip_frame: int,
                 reach: float, q_ref: Optional[np.ndarray] = None, meshes: bool = True, detail: float = 1 / 120):
        import pinocchio as pin

        if q_ref is None:
            q_ref = pin.neutral(model)
        self.model = model
        self.data = model.createData()
        self.chain_joints = [int(j) for j in chain_joints]
        self.tip_frame = int(tip_frame)
        self.reach = float(reach)
        self.parts: list[Part] = []
        self.geom_model = None
        self.mesh_note = ""
        chain_index = {j: i for i, j in enumerate(self.chain_joints)}
        if meshes and urdf_path:
            try:
                self.geom_model = pin.buildGeomFromUrdf(model, urdf_path, pin.VISUAL,
                                                        package_dirs=package_dirs_for(urdf_path))
            except Exception as e:  # noqa: BLE001  (missing mesh files, unreadable formats)
                self.mesh_note = f"visual meshes not loaded ({str(e).splitlines()[0][:200]}); capsules drawn instead"
                log.warning("morphik.viewer: %s", self.mesh_note)
                self.geom_model = None
        if self.geom_model is not None:
            for k, go in enumerate(self.geom_model.geometryObjects):
                mesh = _mesh_of(go.geometry)
                if mesh is None or len(mesh[1]) == 0:
                    continue
                if detail > 0 and len(mesh[1]) > 500:
                    mesh = cluster_decimate(mesh[0], mesh[1], detail * self.reach)
                self.parts.append(Part(go.name, mesh[0], mesh[1], int(go.parentJoint),
                                       chain_index.get(int(go.parentJoint), -1), geom_index=k))
        # capsules for the chain joints whose moving link has no visual geometry of its own
        with_visual = {p.joint for p in self.parts}
        for i, j in enumerate(self.chain_joints):
            if j in with_visual:
                continue
            nxt = ("joint", self.chain_joints[i + 1]) if i + 1 < len(self.chain_joints) else ("frame", self.tip_frame)
            self.parts.append(Part(f"capsule:{model.names[j]}", np.zeros((0, 3), np.float32),
                                   np.zeros((0, 3), np.uint32), j, i, capsule=("joint", j) + nxt))
        # capsule meshes at their length in the reference configuration (a segment is rigid: both ends on
        # the same link when the chain runs down the kinematic tree)
        self.radius = 0.035 * self.reach
        if any(p.capsule for p in self.parts):
            pin.forwardKinematics(model, self.data, np.asarray(q_ref, dtype=np.float64))
            pin.updateFramePlacements(model, self.data)
            for part in self.parts:
                if part.capsule:
                    a = self._point(part.capsule[0], part.capsule[1])
                    b = self._point(part.capsule[2], part.capsule[3])
                    part.length = float(np.linalg.norm(b - a))
                    part.vertices, part.faces = capsule_mesh(self.radius, part.length)
        moving = _descendant_joints(model, self.chain_joints)
        for part in self.parts:
            part.moving = part.joint in moving
        self.has_meshes = any(p.capsule is None for p in self.parts)
        self.triangles = int(sum(len(p.faces) for p in self.parts))

    def poses(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World poses of every part for configurations `Q (K, nq)`: wxyz `(P,K,4)`, positions `(P,K,3)` and
        per-axis scales `(P,K,3)` (1, except a capsule whose segment length differs from the reference)."""
        import pinocchio as pin

        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        P, K = len(self.parts), Q.shape[0]
        wxyz = np.zeros((P, K, 4))
        pos = np.zeros((P, K, 3))
        scale = np.ones((P, K, 3))
        m, d = self.model, self.data
        gd = self.geom_model.createData() if self.geom_model is not None else None
        for k, q in enumerate(Q):
            pin.forwardKinematics(m, d, q)
            pin.updateFramePlacements(m, d)
            if gd is not None:
                pin.updateGeometryPlacements(m, d, self.geom_model, gd)
            for p_i, part in enumerate(self.parts):
                if part.capsule is None:
                    M = gd.oMg[part.geom_index]
                    R, t = M.rotation, M.translation
                    sc = np.ones(3)
                else:
                    a = self._point(part.capsule[0], part.capsule[1])
                    b = self._point(part.capsule[2], part.capsule[3])
                    R, t, length = _segment_frame(a, b)
                    # the mesh has the reference length; stretch its cylinder only if this pose differs
                    sc = np.array([1.0, 1.0, 1.0 if part.length < 1e-9 else length / part.length])
                wxyz[p_i, k] = _quat_wxyz(R)
                pos[p_i, k] = t
                scale[p_i, k] = sc
        return wxyz, pos, scale

    def _point(self, kind: str, idx: int) -> np.ndarray:
        if kind == "joint":
            return np.array(self.data.oMi[idx].translation)
        return np.array(self.data.oMf[idx].translation)

    def bounds(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned world bounds (lo, hi) of the parts' vertices over configurations `Q`."""
        wxyz, pos, scale = self.poses(Q)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for p_i, part in enumerate(self.parts):
            v = part.vertices.astype(np.float64)
            step = max(1, len(v) // 500)
            v = v[::step]
            for k in range(pos.shape[1]):
                w = (_rot_from_wxyz(wxyz[p_i, k]) @ (v * scale[p_i, k]).T).T + pos[p_i, k]
                lo, hi = np.minimum(lo, w.min(0)), np.maximum(hi, w.max(0))
        return lo, hi


def _segment_frame(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A frame at the midpoint of a..b with its z along b - a, and the length."""
    d = b - a
    L = float(np.linalg.norm(d))
    z = d / L if L > 1e-12 else np.array([0.0, 0.0, 1.0])
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - z * np.dot(ref, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z]), 0.5 * (a + b), L


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(R, dtype=np.float64))
    out = np.array([q.w, q.x, q.y, q.z])
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out


def _rot_from_wxyz(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def cluster_decimate(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering simplification: vertices in the same `cell`-sized voxel merge into their mean;
    collapsed and repeated triangles are dropped. Keeps the silhouette to about `cell`; it is for
    drawing (software WebGL in headless Chromium draws a few hundred thousand triangles per frame slowly)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if cell <= 0 or len(f) == 0:
        return vertices, faces
    keys = np.floor(v / cell).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = int(inv.max()) + 1
    sums = np.zeros((n, 3))
    np.add.at(sums, inv, v)
    counts = np.bincount(inv, minlength=n)[:, None]
    nv = sums / counts
    nf = inv[f]
    keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[keep]
    if len(nf) == 0:
        return vertices, faces
    _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
    nf = nf[np.sort(first)]
    used, remap = np.unique(nf, return_inverse=True)
    return nv[used].astype(np.float32), remap.reshape(-1, 3).astype(np.uint32)
