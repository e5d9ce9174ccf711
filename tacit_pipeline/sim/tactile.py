"""Simulated gel tactile fingertips (9DTact stand-in): 20 x 15 depth and force grids.

Paper §IV-A (three 9DTact fingertips, thumb/index/middle), §III-A (an active cell is a
taxel whose gel depth is below the activation depth; the calibrated 20 x 15 grid is
placed in the world by the fixed sensor-to-fingertip calibration and the fingertip
pose), §IV-D (activation depth 8.5 mm); docs/data-format.md, docs/method.md (the simulated gel rests at 9.0 mm).

Sensor frame (the ``{f}_pad`` site): origin at the centre of the gel surface, +z the
outward normal, +x along the 28 mm (20-row) side, +y along the 21 mm (15-col) side.

Gel model: each taxel casts a ray from the gel back face (taxel - rest_depth * n) along
+n against non-robot geoms; its gel depth is min(rest_depth, hit distance). The pad's
normal contact force (MuJoCo contacts on the pad's collision geom) is shared over the
taxels in proportion to their indentation. Each stream drops frames in bursts given by a
two-state Markov chain.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tacit_pipeline.common.protocol import PROTOCOL
from tacit_pipeline.episodes.format import TAXEL_GRID

N_GEOM_GROUPS = 6  # mj_ray's geomgroup mask length (mjNGROUP)


@dataclass
class TactileConfig:
    """All tactile parameters (docs/method.md defaults)."""

    rows: int = TAXEL_GRID[0]  # taxel rows, along the pad's x (the episode format's 20 x 15 grid)
    cols: int = TAXEL_GRID[1]  # taxel columns, along the pad's y
    pad_length: float = 0.028  # gel extent along x (m)
    pad_width: float = 0.021  # gel extent along y (m)
    rest_depth: float = 0.009  # undeformed gel depth (m)
    active_depth: float = PROTOCOL.active_depth  # a taxel is active below this depth (m), Paper §IV-D
    dropout_rate: float = 0.01  # stationary fraction of invalid frames per stream
    mean_burst: float = 3.0  # mean length of an invalid burst (frames)
    target_groups: tuple[int, ...] = (0, 2)  # geom groups the gel senses (static scene, objects)
    pad_geom_probe: float = 0.005  # probe start above the pad site used to find its collision geom (m)
    seed: int = 0  # dropout seed used until reset() gets an rng


def taxel_grid(config: TactileConfig | None = None) -> np.ndarray:
    """Taxel centres (rows, cols, 3) in the sensor frame, on the gel surface (z = 0).

    Cell centres of a regular rows x cols grid over pad_length (x) by pad_width (y),
    centred on the sensor origin (Paper §III-A, the calibrated 20 x 15 grid).
    """
    c = config or TactileConfig()
    x = (np.arange(c.rows) + 0.5) * (c.pad_length / c.rows) - c.pad_length / 2.0
    y = (np.arange(c.cols) + 0.5) * (c.pad_width / c.cols) - c.pad_width / 2.0
    gx, gy = np.meshgrid(x, y, indexing="ij")
    return np.stack([gx, gy, np.zeros_like(gx)], axis=-1)


def taxels_to_world(fingertip_pose: np.ndarray, sensor_to_fingertip: np.ndarray,
                    taxel_positions: np.ndarray) -> np.ndarray:
    """World taxel positions (..., 3) = fingertip_pose @ sensor_to_fingertip @ taxel (docs/data-format.md)."""
    fingertip_pose = np.asarray(fingertip_pose, dtype=np.float64)
    sensor_to_fingertip = np.asarray(sensor_to_fingertip, dtype=np.float64)
    if fingertip_pose.shape != (4, 4) or sensor_to_fingertip.shape != (4, 4):
        raise ValueError("tactile: field fingertip_pose/sensor_to_fingertip: expected (4,4) transforms")
    t = fingertip_pose @ sensor_to_fingertip
    return np.asarray(taxel_positions, dtype=np.float64) @ t[:3, :3].T + t[:3, 3]


def gel_depth(hit_distance: np.ndarray, rest_depth: float) -> np.ndarray:
    """Gel depth per taxel: min(rest_depth, distance from the back face to the object); no hit (<0) -> rest."""
    d = np.asarray(hit_distance, dtype=np.float64)
    return np.where(d < 0, rest_depth, np.minimum(d, rest_depth))


def share_force(normal_force: float, indentation: np.ndarray, fallback_index: int | None) -> np.ndarray:
    """Spread a pad's normal force over its taxels in proportion to indentation.

    The grid sums to ``normal_force``. With force but no indentation (contact at the pad
    rim) the whole force goes to taxel ``fallback_index`` (flat index), if given.
    """
    out = np.zeros(indentation.shape, dtype=np.float64)
    if normal_force <= 0:
        return out
    total = float(indentation.sum())
    if total > 0:
        return normal_force * indentation / total
    if fallback_index is not None:
        out.flat[fallback_index] = normal_force
    return out


def dropout_transition_probs(rate: float, mean_burst: float) -> tuple[float, float]:
    """Two-state chain (valid <-> invalid) with stationary invalid fraction ``rate`` and
    mean invalid-burst length ``mean_burst``: p_exit = 1 / mean_burst, p_enter = rate p_exit / (1 - rate)."""
    if not 0.0 <= rate < 1.0:
        raise ValueError(f"tactile: field dropout_rate: expected in [0, 1), got {rate}")
    if mean_burst < 1.0:
        raise ValueError(f"tactile: field mean_burst: expected >= 1 frame, got {mean_burst}")
    p_exit = 1.0 / mean_burst
    p_enter = rate * p_exit / (1.0 - rate)
    if p_enter > 1.0:
        raise ValueError(f"tactile: field dropout_rate: {rate} unreachable with mean_burst {mean_burst}")
    return p_enter, p_exit


class DropoutChain:
    """Per-stream seeded Markov dropout; ``step()`` -> valid (S,) bool for the next frame."""

    def __init__(self, n_streams: int, rate: float, mean_burst: float, rng=None):
        self.n_streams = int(n_streams)
        self.rate = float(rate)
        self.p_enter, self.p_exit = dropout_transition_probs(rate, mean_burst)
        self.reset(rng)

    def reset(self, rng=None) -> None:
        """Restart the chains; the first state is drawn from the stationary distribution."""
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.invalid = self.rng.random(self.n_streams) < self.rate
        self._started = False

    def step(self) -> np.ndarray:
        if self._started:
            u = self.rng.random(self.n_streams)
            self.invalid = np.where(self.invalid, u >= self.p_exit, u < self.p_enter)
        self._started = True
        return ~self.invalid


def _site_pose(data: mujoco.MjData, site: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.asarray(data.site_xmat[site]).reshape(3, 3)
    pose[:3, 3] = data.site_xpos[site]
    return pose


class TactileSensor:
    """Gel tactile pads at ``pad_sites``; ``read(data)`` -> (depth, force, valid).

    depth (S,20,15) float32 m, force (S,20,15) float32 N, valid (S,) bool. ``data`` must hold
    current kinematics and contacts with their forces (after mj_forward / mj_step).
    ``pad_geoms`` overrides the automatic choice of each pad's collision geom (the
    colliding geom of the pad site's body whose surface lies straight below the site).
    """

    def __init__(self, model: mujoco.MjModel, pad_sites, tip_sites,
                 config: TactileConfig | None = None, pad_geoms=None):
        self.model = model
        self.config = c = config or TactileConfig()
        if not 0.0 < c.active_depth <= c.rest_depth:
            raise ValueError(f"tactile: field active_depth: expected in (0, rest_depth], got {c.active_depth}")
        self.pad_site_ids = [self._site_id(s) for s in pad_sites]
        self.tip_site_ids = [self._site_id(s) for s in tip_sites]
        if len(self.pad_site_ids) != len(self.tip_site_ids) or not self.pad_site_ids:
            raise ValueError(f"tactile: field pad_sites/tip_sites: expected equal non-empty lists, got "
                             f"{len(self.pad_site_ids)} and {len(self.tip_site_ids)}")
        self.n_streams = len(self.pad_site_ids)
        self.taxel_positions = taxel_grid(c)
        self._group_mask = np.zeros(N_GEOM_GROUPS, dtype=np.uint8)
        self._group_mask[list(c.target_groups)] = 1
        groups = np.asarray(model.geom_group)
        self._targets = np.flatnonzero(np.isin(groups, c.target_groups) & (np.asarray(model.geom_rgba)[:, 3] > 0))
        types = np.asarray(model.geom_type)[self._targets]
        self._target_is_plane = types == mujoco.mjtGeom.mjGEOM_PLANE
        self._target_is_box = types == mujoco.mjtGeom.mjGEOM_BOX
        self._is_target = np.zeros(model.ngeom, dtype=bool)
        self._is_target[self._targets] = True
        # bounding sphere of the ray volume (gel slab) of a pad, around its mid-depth point
        self._slab_radius = float(np.sqrt((c.pad_length / 2) ** 2 + (c.pad_width / 2) ** 2 + (c.rest_depth / 2) ** 2))
        data0 = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data0)
        self.sensor_to_fingertip = self._calibrate(data0)
        if pad_geoms is None:
            self.pad_geom_ids = [self._find_pad_geom(data0, s) for s in self.pad_site_ids]
        else:
            self.pad_geom_ids = [self._geom_id(g) for g in pad_geoms]
        self._dropout = DropoutChain(self.n_streams, c.dropout_rate, c.mean_burst, c.seed)
        self._geomid = np.zeros(1, dtype=np.int32)
        self._hold()

    # ------------------------------------------------------------------ setup
    def _site_id(self, site) -> int:
        if isinstance(site, (int, np.integer)):
            return int(site)
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            raise ValueError(f"tactile: field site: expected a site of the model, got {site!r}")
        return sid

    def _geom_id(self, geom) -> int:
        if isinstance(geom, (int, np.integer)):
            return int(geom)
        gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        if gid < 0:
            raise ValueError(f"tactile: field pad_geoms: expected a geom of the model, got {geom!r}")
        return gid

    def _calibrate(self, data0: mujoco.MjData) -> np.ndarray:
        """Fixed pad-to-tip transform (S,4,4) at qpos0; the two sites must be rigidly attached."""
        weld = np.asarray(self.model.body_weldid)
        out = np.zeros((self.n_streams, 4, 4))
        for s, (pad, tip) in enumerate(zip(self.pad_site_ids, self.tip_site_ids)):
            bp, bt = self.model.site_bodyid[pad], self.model.site_bodyid[tip]
            if weld[bp] != weld[bt]:
                raise ValueError(f"tactile: field tip_sites[{s}]: expected a site rigidly attached to pad site {pad}")
            out[s] = np.linalg.inv(_site_pose(data0, tip)) @ _site_pose(data0, pad)
        return out

    def _find_pad_geom(self, data0: mujoco.MjData, site: int) -> int:
        """The colliding geom of the site's body first met by a probe ray along -z from above the site."""
        m = self.model
        body = m.site_bodyid[site]
        pose = _site_pose(data0, site)
        n = pose[:3, 2]
        start = pose[:3, 3] + self.config.pad_geom_probe * n
        best, best_d = -1, np.inf
        for g in np.flatnonzero(np.asarray(m.geom_bodyid) == body):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue
            d = mujoco.mju_rayGeom(data0.geom_xpos[g], data0.geom_xmat[g], m.geom_size[g], start, -n,
                                   int(m.geom_type[g]), None)
            if 0 <= d < best_d:
                best, best_d = int(g), d
        if best < 0:
            raise ValueError(f"tactile: field pad_sites: no colliding geom below pad site {site} on its body")
        return best

    def _hold(self) -> None:
        shape = (self.n_streams,) + self.taxel_positions.shape[:2]
        self._last_depth = np.full(shape, self.config.rest_depth, dtype=np.float32)
        self._last_force = np.zeros(shape, dtype=np.float32)

    def reset(self, rng=None) -> None:
        """Restart dropout chains (Generator or int seed) and the held values (rest, no force)."""
        self._dropout.reset(rng)
        self._hold()

    # ------------------------------------------------------------------ reading
    def pad_poses(self, data: mujoco.MjData) -> np.ndarray:
        """World pose (S,4,4) of each sensor frame."""
        return np.stack([_site_pose(data, s) for s in self.pad_site_ids])

    def _near_targets(self, data: mujoco.MjData, pose: np.ndarray) -> bool:
        """Whether any sensed geom can reach the gel slab of a pad (bounding-sphere test)."""
        if self._targets.size == 0:
            return False
        centre = pose[:3, 3] - 0.5 * self.config.rest_depth * pose[:3, 2]
        pos = np.asarray(data.geom_xpos)[self._targets]
        dist = np.linalg.norm(pos - centre, axis=1)
        near = dist <= np.asarray(self.model.geom_rbound)[self._targets] + self._slab_radius
        if self._target_is_plane.any():
            normals = np.asarray(data.geom_xmat)[self._targets[self._target_is_plane]].reshape(-1, 3, 3)[:, :, 2]
            off = np.einsum("ij,ij->i", centre - pos[self._target_is_plane], normals)
            near[self._target_is_plane] = off <= self._slab_radius
        box = self._target_is_box & near
        if box.any():  # boxes (tables, walls): exact distance to the oriented box
            ids = self._targets[box]
            rot = np.asarray(data.geom_xmat)[ids].reshape(-1, 3, 3)
            local = np.einsum("gji,gj->gi", rot, centre - pos[box])
            outside = np.clip(np.abs(local) - np.asarray(self.model.geom_size)[ids], 0.0, None)
            near[box] = np.linalg.norm(outside, axis=1) <= self._slab_radius
        return bool(near.any())

    def _pad_hits(self, data: mujoco.MjData, pose: np.ndarray) -> np.ndarray:
        """Back-face-to-object ray distance per taxel (rows, cols), -1 for no hit."""
        c = self.config
        n = np.ascontiguousarray(pose[:3, 2])
        world = self.taxel_positions @ pose[:3, :3].T + pose[:3, 3]
        origins = (world - c.rest_depth * n).reshape(-1, 3)
        hits = np.empty(origins.shape[0])
        for k, p in enumerate(origins):
            hits[k] = mujoco.mj_ray(self.model, data, p, n, self._group_mask, 1, -1, self._geomid, None)
        return hits.reshape(self.taxel_positions.shape[:2])

    def pad_contact_force(self, data: mujoco.MjData, s: int) -> tuple[float, np.ndarray | None]:
        """Sum of normal contact forces on pad s's collision geom from sensed geoms, and their
        force-weighted world application point (None without force)."""
        ncon = data.ncon
        if ncon == 0:
            return 0.0, None
        g1 = np.asarray(data.contact.geom1)[:ncon]
        g2 = np.asarray(data.contact.geom2)[:ncon]
        pad = self.pad_geom_ids[s]
        other = np.where(g1 == pad, g2, np.where(g2 == pad, g1, -1))
        idx = np.flatnonzero((other >= 0) & self._is_target[np.maximum(other, 0)]
                             & (np.asarray(data.contact.efc_address)[:ncon] >= 0))
        total, point = 0.0, np.zeros(3)
        wrench = np.zeros(6)
        for i in idx:
            mujoco.mj_contactForce(self.model, data, int(i), wrench)
            fn = max(float(wrench[0]), 0.0)
            total += fn
            point += fn * np.asarray(data.contact.pos[i])
        return total, (point / total if total > 0 else None)

    def read(self, data: mujoco.MjData):
        """One tactile frame: depth (S,20,15) float32 m, force (S,20,15) float32 N, valid (S,) bool.

        Invalid streams (dropout) repeat their last values with valid False.
        """
        c = self.config
        valid = self._dropout.step()
        depth = self._last_depth.copy()
        force = self._last_force.copy()
        for s in np.flatnonzero(valid):
            pose = _site_pose(data, self.pad_site_ids[s])
            if self._near_targets(data, pose):
                d = gel_depth(self._pad_hits(data, pose), c.rest_depth)
            else:
                d = np.full(self.taxel_positions.shape[:2], c.rest_depth)
            fn, point = self.pad_contact_force(data, s)
            fallback = None
            if point is not None:
                local = (point - pose[:3, 3]) @ pose[:3, :3]
                fallback = int(np.argmin(np.sum((self.taxel_positions[..., :2] - local[:2]) ** 2, axis=-1)))
            depth[s] = d
            force[s] = share_force(fn, c.rest_depth - d, fallback)
        self._last_depth, self._last_force = depth, force
        return depth.copy(), force.copy(), valid.copy()
