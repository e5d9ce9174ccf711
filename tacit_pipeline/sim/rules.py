"""Success rules of every scene family over per-step arrays (Paper §IV-D, simulation; Paper §IV "Simulation").

Success: the endpoint geometry (``endpoint_ok``) holds for ``success_hold_steps`` consecutive control steps
while the objects are quasi-static (speed below a threshold): ball centre inside the basket volume; peg bottom
below the fixture top with its centre inside the hole (peg_grid: the hole where its configuration put the
fixture, relative pose); both fruits inside the basket (containment); the tower base / cube 1 / cube 2 in
relative pose (stacked). Handover (``handover_success``): a confirmed transfer (hand 1 touching the jug, hand 0
not, the jug clear of the table, ``transfer_hold_steps`` consecutive steps) followed by the jug inside the basket
for ``success_hold_steps`` steps while quasi-static.

Each rule reads only the objects' truth poses, speeds and hand contacts (arrays a trial log carries) and the
thresholds of ``TaskConfig``, and dispatches on the task's scene family (``families.scene``). Pure numpy, no
MuJoCo: the evaluation reads them without the simulator, the env applies them step by step.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.sim.families import BIMANUAL_TASKS, scene
from tacit_pipeline.sim.task_config import TaskConfig


def target_xy(task: str, cfg: TaskConfig) -> np.ndarray:
    """Centre (2,) of the receptacle: basket (ball, fruit), fixture hole (peg) or base block (cube);
    peg_grid: the hole of its centre configuration (the env knows where a configuration moved it:
    ``SimEnv.receptacle_xy``)."""
    return np.asarray({"ball": cfg.basket_center_xy, "fruit": cfg.basket_center_xy, "peg": cfg.fixture_center_xy,
                       "cube": cfg.cube_base_center_xy, "peg_grid": cfg.fixture_center_xy,
                       "handover": cfg.handover_basket_centers[0]}[scene(task)], float)


def quat_to_mat(quat) -> np.ndarray:
    """3 x 3 rotation matrix of a (w, x, y, z) quaternion: MuJoCo's ``mju_quat2Mat`` operation for operation
    (the identity quaternion exactly, else the products and sums in its order), so its results are bit for bit
    those of the simulator's own conversion, here without MuJoCo (tests/test_task_rules.py compares them)."""
    w, x, y, z = (float(v) for v in np.asarray(quat, float).reshape(4))
    if w == 1 and x == 0 and y == 0 and z == 0:
        return np.eye(3)
    q00, q01, q02, q03 = w * w, w * x, w * y, w * z
    q11, q12, q13, q22, q23, q33 = x * x, x * y, x * z, y * y, y * z, z * z
    return np.array([[(q00 - q22) + (q11 - q33), 2 * (q12 - q03), 2 * (q13 + q02)],
                     [2 * (q12 + q03), (q00 + q22) - (q11 + q33), 2 * (q23 - q01)],
                     [2 * (q13 - q02), 2 * (q23 + q01), (q00 - q22) - (q11 - q33)]])


def peg_bottom_z(pose7: np.ndarray, cfg: TaskConfig) -> float:
    """Lowest corner height of the peg box from its (7,) position + quaternion."""
    R = quat_to_mat(pose7[3:])
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(cfg.peg_half)
    return float(np.min(pose7[2] + corners @ R[2]))


def in_basket(pose7: np.ndarray, cfg: TaskConfig) -> bool:
    """Containment (Paper §IV-D): the object centre inside the basket volume."""
    p = np.asarray(pose7, float)
    inner = np.asarray(cfg.basket_inner_half)
    inside = np.all(np.abs(p[:2] - np.asarray(cfg.basket_center_xy)) < inner)
    return bool(inside and 0.0 < p[2] < cfg.basket_wall_height)


def fruit_contained(poses: np.ndarray, cfg: TaskConfig) -> bool:
    """Fruit endpoint (Paper §IV-D "containment for fruit"): both fruits inside the basket."""
    return all(in_basket(p, cfg) for p in np.asarray(poses, float))


def cube_base_pose(cfg: TaskConfig) -> np.ndarray:
    """(7,) pose of the fixed base block (upright, at its centre)."""
    cx, cy = cfg.cube_base_center_xy
    return np.array([cx, cy, cfg.cube_base_half, 1.0, 0.0, 0.0, 0.0])


def stacked(lower7: np.ndarray, upper7: np.ndarray, cfg: TaskConfig, lower_half: float | None = None) -> bool:
    """Relative pose "stacked" (Paper §IV-D "relative pose for cube"): the upper cube's centre
    within ``stack_xy_tolerance`` of the lower block's in xy, one half-height of each above it
    (within ``stack_z_tolerance``), and the upper cube upright (z axis within
    ``stack_tilt_tolerance`` of vertical). ``lower_half``: the lower block's half-height
    (default a cube's; the base block's for the first stack)."""
    lo, up = np.asarray(lower7, float), np.asarray(upper7, float)
    lower_half = cfg.cube_half if lower_half is None else lower_half
    rise = up[2] - lo[2] - (lower_half + cfg.cube_half)
    tilt = float(np.arccos(np.clip(quat_to_mat(up[3:])[2, 2], -1.0, 1.0)))
    return bool(np.linalg.norm(up[:2] - lo[:2]) < cfg.stack_xy_tolerance and abs(rise) < cfg.stack_z_tolerance
                and tilt < cfg.stack_tilt_tolerance)


def cube_tower(poses: np.ndarray, cfg: TaskConfig) -> bool:
    """Cube endpoint: cube 1 stacked on the base block and cube 2 stacked on cube 1."""
    c1, c2 = np.asarray(poses, float)
    return stacked(cube_base_pose(cfg), c1, cfg, cfg.cube_base_half) and stacked(c1, c2, cfg)


def peg_inserted(pose7: np.ndarray, hole_xy, cfg: TaskConfig) -> bool:
    """Peg endpoint: the peg centre inside the square hole at ``hole_xy`` and its bottom below the
    fixture top (relative pose of peg and hole)."""
    p = np.asarray(pose7, float)
    inside = bool(np.all(np.abs(p[:2] - np.asarray(hole_xy, float)) < cfg.fixture_hole_half))
    return inside and peg_bottom_z(p, cfg) < cfg.fixture_height


def given_receptacle_xy(task: str, fixture_xy) -> np.ndarray:
    if fixture_xy is None:
        raise ValueError(f"sim {task}: field fixture_xy: expected the hole xy of the configuration (the fixture "
                         "moves with the peg; episodes record it in attrs['fixture_xy']), got None")
    xy = np.asarray(fixture_xy, float)
    if xy.shape != (2,):
        raise ValueError(f"sim {task}: field fixture_xy: expected (2,), got shape {xy.shape}")
    return xy


def jug_bottom_z(pose7: np.ndarray, cfg: TaskConfig) -> float:
    """Lowest point height of the jug's cylinder body from its (7,) pose (any tilt)."""
    up = abs(float(quat_to_mat(np.asarray(pose7, float)[3:])[2, 2]))
    return float(pose7[2] - cfg.jug_half_height * up - cfg.jug_radius * np.sqrt(max(0.0, 1.0 - up * up)))


def jug_in_basket(pose7: np.ndarray, basket_xy, cfg: TaskConfig) -> bool:
    """Handover containment (Paper §IV "Simulation", "basket containment"): the jug centre inside the basket's
    inner footprint at ``basket_xy`` and its lowest point below the basket rim (above the floor plane z = 0)."""
    p = np.asarray(pose7, float)
    inside = bool(np.all(np.abs(p[:2] - np.asarray(basket_xy, float)) < np.asarray(cfg.handover_basket_inner_half)))
    return inside and 0.0 < jug_bottom_z(p, cfg) < cfg.basket_wall_height


def transfer_frames(objects: np.ndarray, contacts: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Per frame (T,) bool: the jug held by hand 1 alone (hand 1 touching it, hand 0 not) and clear of the
    table by ``transfer_clearance``. ``objects`` (T, 1, 7), ``contacts`` (T, 2) hand-touches-jug flags."""
    o, c = np.asarray(objects, float), np.asarray(contacts, bool)
    if c.ndim != 2 or c.shape != (len(o), 2):
        raise ValueError(f"sim handover: field contacts: expected ({len(o)}, 2) per-hand jug contact, got {c.shape}")
    clear = np.array([jug_bottom_z(p, cfg) > cfg.transfer_clearance for p in o[:, 0]])
    return c[:, 1] & ~c[:, 0] & clear


def first_confirmed(flags: np.ndarray, hold: int) -> int:
    """Index of the frame ending the first run of ``hold`` consecutive true flags, or -1."""
    streak = 0
    for t, f in enumerate(np.asarray(flags, bool)):
        streak = streak + 1 if f else 0
        if streak >= hold:
            return t
    return -1


def handover_success(objects: np.ndarray, speeds: np.ndarray, contacts: np.ndarray, basket_xy,
                     cfg: TaskConfig) -> bool:
    """Handover success (Paper §IV "Simulation": "confirmed transfer followed by basket containment"): a
    transfer confirmed over ``transfer_hold_steps`` consecutive frames (``transfer_frames``), then, at or after
    it, the jug inside the basket for ``success_hold_steps`` consecutive quasi-static frames."""
    t0 = first_confirmed(transfer_frames(objects, contacts, cfg), cfg.transfer_hold_steps)
    if t0 < 0:
        return False
    o, v = np.asarray(objects, float)[t0:], np.asarray(speeds, float)[t0:]
    ok = [jug_in_basket(p[0], basket_xy, cfg) and quasi_static(sp, cfg) for p, sp in zip(o, v)]
    return first_confirmed(ok, cfg.success_hold_steps) >= 0


def endpoint_ok(task: str, poses: np.ndarray, cfg: TaskConfig, fixture_xy=None) -> bool:
    """Task endpoint geometry (Paper §IV-D): ball inside the basket volume; peg inserted
    (bottom below the fixture top, centre inside the hole); both fruits in the basket; the
    cube tower stacked. ``poses``: (7,) or (K, 7) truth poses of the task's objects.
    ``fixture_xy``: peg_grid only (required there), the hole xy its configuration put the fixture at;
    handover: the basket xy (containment only; the transfer is ``handover_success``'s)."""
    s = scene(task)
    if s == "handover":
        p = np.asarray(poses, float)
        return jug_in_basket(p[0] if p.ndim == 2 else p, given_receptacle_xy(task, fixture_xy), cfg)
    if s == "peg_grid":
        p = np.asarray(poses, float)
        return peg_inserted(p[0] if p.ndim == 2 else p, given_receptacle_xy(task, fixture_xy), cfg)
    if s == "fruit":
        return fruit_contained(poses, cfg)
    if s == "cube":
        return cube_tower(poses, cfg)
    p = np.asarray(poses, float)
    p = p[0] if p.ndim == 2 else p
    c = target_xy(task, cfg)
    if s == "ball":
        inner = np.asarray(cfg.basket_inner_half)
        return bool(np.all(np.abs(p[:2] - c) < inner) and 0.0 < p[2] < cfg.basket_wall_height)
    return peg_inserted(p, c, cfg)


def quasi_static(speed: float, cfg: TaskConfig) -> bool:
    """Object speed below the quasi-static threshold (Paper §IV-D); the env passes the largest
    speed among the task's objects, so every object must be still."""
    return bool(speed < cfg.quasi_static_speed)


def success_streak(previous: int, ok: bool, still: bool) -> int:
    """Consecutive-step counter of the success criterion (resets when it fails)."""
    return previous + 1 if (ok and still) else 0


def success_over(task: str, objects: np.ndarray, speeds: np.ndarray, cfg: TaskConfig, fixture_xy=None,
                 contacts=None) -> bool:
    """The simulation success rule over a recorded trajectory (Paper §IV-D): endpoint geometry
    held ``success_hold_steps`` consecutive steps while quasi-static. ``objects`` (T, K, 7),
    ``speeds`` (T,) the largest object speed per step; ``fixture_xy`` as ``endpoint_ok`` (peg_grid;
    handover: the basket xy). Handover also needs ``contacts`` (T, 2), each hand touching the jug
    (``handover_success``: confirmed transfer, then containment)."""
    if task in BIMANUAL_TASKS:
        if contacts is None:
            raise ValueError("sim handover: field contacts: expected (T, 2) per-hand jug contact, got None")
        return handover_success(objects, speeds, contacts, given_receptacle_xy(task, fixture_xy), cfg)
    return bool(np.any(success_frames(task, objects, speeds, cfg, fixture_xy)))


def success_frames(task: str, objects: np.ndarray, speeds: np.ndarray, cfg: TaskConfig, fixture_xy=None) -> np.ndarray:
    """Per frame (T,) bool: the simulation success rule (Paper §IV-D) decided by that frame, i.e. True from the
    frame whose streak of endpoint geometry (``endpoint_ok``) while quasi-static (``speeds`` (T,), the largest
    object speed) reaches ``success_hold_steps``, the step at which the env's latched ``success()`` turns True.
    ``objects`` (T, K, 7). Not for handover (``handover_success`` needs the per-hand contacts)."""
    if task in BIMANUAL_TASKS:
        raise ValueError("sim handover: field task: expected a one-arm task (handover success is handover_success)")
    o, v = np.asarray(objects, float), np.asarray(speeds, float)
    if v.shape != (len(o),):
        raise ValueError(f"sim {task}: field speeds: expected ({len(o)},) per-step object speed, got {v.shape}")
    out = np.zeros(len(o), bool)
    streak = 0
    for t, (poses, speed) in enumerate(zip(o, v)):
        streak = success_streak(streak, endpoint_ok(task, poses, cfg, fixture_xy), quasi_static(speed, cfg))
        if streak >= cfg.success_hold_steps:
            out[t:] = True
            break
    return out
