"""Simulated RGB-D camera (RealSense D455 stand-in) by CPU ray casting in MuJoCo.

Paper §IV-A (hardware: one front RealSense D455) and §III-A (camera points are the
depth image unprojected with the intrinsics and transformed by the camera-to-base
extrinsic); docs/data-format.md (frames and units).

The depth image is the z-depth along the optical axis in units of ``depth_scale``
(uint16, 0 = no return), as a RealSense z16 stream. Rays are cast with
``mujoco.mj_multiRay`` (no OpenGL). The colour image is registered to depth: each pixel
takes the colour of the geom its ray hits, Lambert-shaded with the hit normal.

Pixel convention: pixel (row v, column u) looks along ``K^-1 [u, v, 1]`` with integer u,
v, so ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy`` unprojects exactly.

Speed: geoms of the static scene (group 0) are cast once and cached while their poses
do not change; each frame casts only the moving groups and keeps the nearer hit.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

N_GEOM_GROUPS = 6  # mj_multiRay's geomgroup mask length (mjNGROUP)
STATIC_GROUP = 0  # group of the static scene (table, basket, fixture)
DEFAULT_GEOM_RGBA = (0.5, 0.5, 0.5, 1.0)  # MuJoCo's default; a material colour overrides it


@dataclass
class CameraConfig:
    """All camera parameters; defaults follow the D455 depth stream at 424 x 240."""

    width: int = 424
    height: int = 240
    hfov_deg: float = 87.0  # D455 depth horizontal field of view
    eye: tuple[float, float, float] = (1.25, 0.0, 0.75)  # camera origin, world (m)
    target: tuple[float, float, float] = (0.55, 0.0, 0.05)  # look-at point, world (m)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)  # world up hint
    depth_scale: float = 0.001  # metres per depth unit (RealSense z16)
    min_range: float = 0.2  # z-depth below this is no return (m)
    max_range: float = 3.0  # z-depth above this is no return (m)
    noise: bool = True  # add depth noise and edge dropout
    depth_noise_coeff: float = 0.002  # sigma_z = coeff * z^2 (1/m): 2 mm at 1 m (stereo RMS law)
    depth_noise_floor: float = 0.0  # constant sigma added in quadrature (m)
    edge_threshold: float = 0.05  # neighbour z-jump, relative to the nearer z, that marks a discontinuity
    edge_dropout: float = 0.5  # probability an edge pixel returns no depth
    geom_groups: tuple[int, ...] = (0, 1, 2)  # geom groups the camera sees (3 = invisible helpers)
    cache_static: bool = True  # cast the static group once and reuse it
    light_dir: tuple[float, float, float] = (-0.3, 0.2, -1.0)  # direction light travels, world
    ambient: float = 0.35  # ambient share of shading
    diffuse: float = 0.65  # Lambert share of shading
    background_rgb: tuple[int, int, int] = (0, 0, 0)  # colour of pixels that hit nothing
    seed: int = 0  # noise seed used when render() gets no rng


def look_at_extrinsic(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world (4,4) with OpenCV axes: x right, y down, z forward (Paper §III-A)."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    if np.linalg.norm(forward) == 0:
        raise ValueError("camera: field eye/target: expected distinct points, got equal")
    z = forward / np.linalg.norm(forward)
    right = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("camera: field up: expected a vector not parallel to the view direction")
    x = right / np.linalg.norm(right)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def pinhole_intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Pinhole K (3,3) with square pixels, principal point at the image centre."""
    if width <= 0 or height <= 0:
        raise ValueError(f"camera: field width/height: expected positive, got {width}x{height}")
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"camera: field hfov_deg: expected in (0, 180), got {hfov_deg}")
    f = 0.5 * width / np.tan(np.deg2rad(hfov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def pixel_rays(intrinsics: np.ndarray, width: int, height: int) -> np.ndarray:
    """Camera-frame ray per pixel, (H, W, 3), scaled so its z component is 1."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    return pix @ np.linalg.inv(intrinsics).T


def depth_noise_sigma(z: np.ndarray, coeff: float, floor: float = 0.0) -> np.ndarray:
    """Stereo depth noise: sigma grows with the square of range, sigma = hypot(c z^2, floor)."""
    quad = coeff * np.square(z)
    return np.hypot(quad, floor) if floor else quad


def depth_edges(z: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels beside a depth discontinuity: a 4-neighbour z jump above ``threshold`` times
    the nearer of the two depths (relative, so steep but smooth surfaces far away are no edge).

    ``z`` is metres with NaN for no return; a hit beside a no-return pixel is an edge.
    """
    hit = np.isfinite(z)
    f = np.where(hit, z, np.inf)
    edge = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        for a, b in ((f[1:], f[:-1]), (f[:, 1:], f[:, :-1])):
            jump = ~(np.abs(a - b) <= threshold * np.minimum(a, b))  # inf - inf is NaN: a jump
            if a.shape[0] == z.shape[0] - 1:
                edge[1:] |= jump
                edge[:-1] |= jump
            else:
                edge[:, 1:] |= jump
                edge[:, :-1] |= jump
    return edge & hit


def lambert_shade(base_rgb: np.ndarray, normals: np.ndarray, ray_dirs: np.ndarray,
                  light_dir: np.ndarray, ambient: float, diffuse: float) -> np.ndarray:
    """Lambert shading ambient + diffuse * max(0, n . -l), normals turned to face the camera."""
    light = -np.asarray(light_dir, dtype=np.float64)
    light = light / np.linalg.norm(light)
    facing = np.sign(-np.sum(normals * ray_dirs, axis=-1, keepdims=True))
    facing[facing == 0] = 1.0
    lam = np.clip(np.sum(normals * facing * light, axis=-1, keepdims=True), 0.0, None)
    return np.clip(base_rgb * (ambient + diffuse * lam), 0.0, 1.0)


def geom_colors(model: mujoco.MjModel) -> np.ndarray:
    """Per-geom RGB (ngeom, 3): geom_rgba, or the material colour where rgba is MuJoCo's default."""
    rgba = np.array(model.geom_rgba, dtype=np.float64)
    matid = np.asarray(model.geom_matid)
    default = np.all(np.isclose(rgba, DEFAULT_GEOM_RGBA), axis=1)
    use_mat = (matid >= 0) & default
    rgba[use_mat] = np.asarray(model.mat_rgba)[matid[use_mat]]
    return rgba[:, :3]


def _group_mask(groups) -> np.ndarray:
    mask = np.zeros(N_GEOM_GROUPS, dtype=np.uint8)
    for g in groups:
        if not 0 <= int(g) < N_GEOM_GROUPS:
            raise ValueError(f"camera: field geom_groups: expected groups in 0..5, got {g}")
        mask[int(g)] = 1
    return mask


def bounding_box_pixels(centres_cam: np.ndarray, radii: np.ndarray, intrinsics: np.ndarray,
                        width: int, height: int, near: float) -> np.ndarray:
    """Image mask (H,W) of pixels whose rays can meet any of the given bounding spheres.

    Each sphere (camera-frame centre, radius) is bounded by its axis-aligned cube; the
    pixel box of the cube's 8 projected corners contains the sphere's image. A cube that
    reaches behind ``near`` (or a radius of 0, MuJoCo's "unbounded") marks the whole image.
    """
    mask = np.zeros((height, width), dtype=bool)
    if len(radii) == 0:
        return mask
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = centres_cam[:, None, :] + radii[:, None, None] * signs[None]  # (G, 8, 3)
    if np.any(radii <= 0) or np.any(corners[..., 2] < near):
        in_front = (radii > 0) & np.all(corners[..., 2] >= near, axis=1)
        beyond = (radii > 0) & np.all(corners[..., 2] < near, axis=1)
        if np.any(~in_front & ~beyond):
            mask[:] = True
            return mask
        corners = corners[in_front]
    if len(corners) == 0:
        return mask
    u = intrinsics[0, 0] * corners[..., 0] / corners[..., 2] + intrinsics[0, 2]
    v = intrinsics[1, 1] * corners[..., 1] / corners[..., 2] + intrinsics[1, 2]
    u0 = np.clip(np.floor(u.min(axis=1)), 0, width).astype(int)
    u1 = np.clip(np.ceil(u.max(axis=1)) + 1, 0, width).astype(int)
    v0 = np.clip(np.floor(v.min(axis=1)), 0, height).astype(int)
    v1 = np.clip(np.ceil(v.max(axis=1)) + 1, 0, height).astype(int)
    for a, b, c, d in zip(v0, v1, u0, u1):
        mask[a:b, c:d] = True
    return mask


class RayCamera:
    """Ray-cast RGB-D camera; ``render(data)`` -> (depth uint16 (H,W), rgb uint8 (H,W,3))."""

    def __init__(self, model: mujoco.MjModel, config: CameraConfig | None = None):
        self.model = model
        self.config = config or CameraConfig()
        c = self.config
        if not 0.0 < c.min_range < c.max_range:
            raise ValueError(f"camera: field min_range/max_range: expected 0 < min < max, got {c.min_range}, "
                             f"{c.max_range}")
        if c.depth_scale <= 0 or c.max_range / c.depth_scale > np.iinfo(np.uint16).max:
            raise ValueError("camera: field depth_scale: expected > 0 with max_range/depth_scale <= 65535, got "
                             f"{c.depth_scale}")
        if not 0.0 <= c.edge_dropout <= 1.0:
            raise ValueError(f"camera: field edge_dropout: expected a probability, got {c.edge_dropout}")
        self.intrinsics = pinhole_intrinsics(c.width, c.height, c.hfov_deg)
        self.extrinsic = look_at_extrinsic(c.eye, c.target, c.up)
        self.depth_scale = float(c.depth_scale)
        self._rng = np.random.default_rng(c.seed)
        rays_cam = pixel_rays(self.intrinsics, c.width, c.height).reshape(-1, 3)
        # world ray per pixel with unit z along the optical axis: hit distance == z-depth
        self._vec = np.ascontiguousarray(rays_cam @ self.extrinsic[:3, :3].T)
        self._unit = self._vec / np.linalg.norm(self._vec, axis=1, keepdims=True)
        self._cutoff = c.max_range * float(np.max(np.linalg.norm(self._vec, axis=1)))
        self._eye = np.ascontiguousarray(self.extrinsic[:3, 3])
        self._n = c.width * c.height
        self._colors = geom_colors(model)
        groups = set(int(g) for g in c.geom_groups)
        self._all_mask = _group_mask(groups)
        self._static_mask = _group_mask(groups & {STATIC_GROUP})
        self._dynamic_mask = _group_mask(groups - {STATIC_GROUP})
        geom_group = np.asarray(model.geom_group)
        self._static_geoms = np.flatnonzero(geom_group == STATIC_GROUP)
        self._dynamic_geoms = np.flatnonzero(np.isin(geom_group, sorted(groups - {STATIC_GROUP}))
                                             & (np.asarray(model.geom_rgba)[:, 3] > 0))
        self._cache = None  # static cast: geom xpos, xmat, then geomid, z, normal, rgb per pixel

    # ------------------------------------------------------------------ ray casting
    def _multi_ray(self, data: mujoco.MjData, mask: np.ndarray, vec: np.ndarray | None = None):
        vec = self._vec if vec is None else vec
        n = vec.shape[0]
        gid, dist, nrm = np.empty(n, np.int32), np.empty(n), np.empty(3 * n)
        if n:
            mujoco.mj_multiRay(self.model, data, self._eye, vec.ravel(), mask, 1, -1,
                               gid, dist, nrm, n, self._cutoff)
        return gid, dist, nrm.reshape(-1, 3)

    def _static_cast(self, data: mujoco.MjData):
        pos = np.array(data.geom_xpos[self._static_geoms])
        mat = np.array(data.geom_xmat[self._static_geoms])
        if self._cache is not None and np.array_equal(pos, self._cache[0]) and np.array_equal(mat, self._cache[1]):
            return self._cache[2:]
        gid, z, nrm = self._multi_ray(data, self._static_mask)
        self._cache = (pos, mat, gid, z, nrm, self._shade_flat(gid, nrm, self._unit))
        return self._cache[2:]

    def dynamic_pixels(self, data: mujoco.MjData) -> np.ndarray:
        """Flat indices of pixels whose rays may meet a moving (non-static) geom this frame."""
        if self._dynamic_geoms.size == 0 or not self._dynamic_mask.any():
            return np.zeros(0, dtype=np.int64)
        world_to_cam = self.extrinsic[:3, :3].T
        centres = (np.asarray(data.geom_xpos)[self._dynamic_geoms] - self._eye) @ world_to_cam.T
        radii = np.asarray(self.model.geom_rbound)[self._dynamic_geoms]
        c = self.config
        mask = bounding_box_pixels(centres, radii, self.intrinsics, c.width, c.height, near=1e-3)
        return np.flatnonzero(mask.ravel())

    def _compose(self, data: mujoco.MjData):
        """Flat per-pixel (geom id, z, normal, rgb uint8) of the nearest visible hit."""
        if not self.config.cache_static:
            gid, z, nrm = self._multi_ray(data, self._all_mask)
            return gid, z, nrm, self._shade_flat(gid, nrm, self._unit)
        sgid, sz, snrm, srgb = self._static_cast(data)
        idx = self.dynamic_pixels(data)
        gid, z, nrm, rgb = sgid.copy(), sz.copy(), snrm.copy(), srgb.copy()
        if idx.size:
            dgid, dz, dnrm = self._multi_ray(data, self._dynamic_mask, np.ascontiguousarray(self._vec[idx]))
            nearer = (dgid >= 0) & ((sgid[idx] < 0) | (dz < sz[idx]))
            sel = idx[nearer]
            gid[sel], z[sel], nrm[sel] = dgid[nearer], dz[nearer], dnrm[nearer]
            rgb[sel] = self._shade_flat(dgid[nearer], dnrm[nearer], self._unit[sel])
        return gid, z, nrm, rgb

    def cast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free cast: z-depth (H,W) metres (NaN = no hit), geom id (H,W) (-1), normal (H,W,3)."""
        gid, z, nrm, _ = self._compose(data)
        c = self.config
        shape = (c.height, c.width)
        return np.where(gid >= 0, z, np.nan).reshape(shape), gid.reshape(shape), nrm.reshape(shape + (3,))

    # ------------------------------------------------------------------ images
    def _shade_flat(self, gid: np.ndarray, normals: np.ndarray, unit_rays: np.ndarray) -> np.ndarray:
        c = self.config
        hit = gid >= 0
        base = self._colors[np.where(hit, gid, 0)]
        rgb = lambert_shade(base, normals, unit_rays, np.asarray(c.light_dir), c.ambient, c.diffuse)
        rgb = np.where(hit[:, None], rgb * 255.0, np.asarray(c.background_rgb, dtype=np.float64))
        return np.round(rgb).astype(np.uint8)

    def depth_image(self, z: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Quantised z16 depth (H,W) from metres (NaN = no hit): noise and edge dropout if
        enabled, then range gating (outside [min_range, max_range] -> 0)."""
        c = self.config
        z = np.array(z, dtype=np.float64)
        hit = np.isfinite(z)
        if c.noise:
            edge_idx = np.flatnonzero(depth_edges(z, c.edge_threshold))
            drop = edge_idx[rng.random(edge_idx.size) < c.edge_dropout]
            z[~hit] = 0.0
            z += depth_noise_sigma(z, c.depth_noise_coeff, c.depth_noise_floor) * rng.standard_normal(z.shape)
            hit.flat[drop] = False
        keep = hit & (z >= c.min_range) & (z <= c.max_range)
        units = np.round(np.where(keep, z, 0.0) / c.depth_scale)
        return units.astype(np.uint16)

    def render(self, data: mujoco.MjData, rng: np.random.Generator | int | None = None):
        """One RGB-D frame: (depth uint16 (H,W), 0 = no return; rgb uint8 (H,W,3)).

        ``data`` must hold current kinematics (after mj_forward / mj_step). ``rng`` seeds the
        noise (a Generator or an int); None uses the camera's own generator.
        """
        if rng is None:
            rng = self._rng
        elif not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        gid, z, _, rgb = self._compose(data)
        c = self.config
        z = np.where(gid >= 0, z, np.nan).reshape(c.height, c.width)
        return self.depth_image(z, rng), rgb.reshape(c.height, c.width, 3)
