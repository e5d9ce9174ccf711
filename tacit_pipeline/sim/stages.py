"""Stage metrics of every scene family over per-step arrays (Paper §IV-D; ours for ball and peg).

``stage_metrics`` (per frame ``stage_frames`` for ball and peg): Table V's fixed stage metrics for fruit, cube
and peg_grid, handover's, and ours for ball and peg (the paper scores its real ball and peg trials by stage
from video). Ball: touched (first tactile activation), grasped (the hand touches the ball and it is off the
table: centre over ``grasp_rise`` above its start), lifted (centre over ``stage_lift_height`` above its start),
over_basket (lifted within ``over_basket_radius`` of the basket centre in xy), released_inside (inside the
basket volume, the hand not touching it), each reached at or after the one before, and placed, the success
rule itself. Peg: touched, grasped, lifted as the ball's, above_hole (lifted over the hole's opening), in
order; moved (Table VI's "peg moved", counted on its own) and inserted (the success rule). Every rule reads
only per-step arrays a trial log carries: the object poses, the hand-object contacts, the tactile activation
and the object speed (simulator truth the policy never sees). ``STAGE_CHAINS`` orders each task's stages for
a failed trial's "last stage reached", ``SECURED_STAGES`` names the stages that mean an object is in hand.
The per-task tables are live views of the task registry over the per-family ones (``SCENE_STAGES`` ...).
Pure numpy, no MuJoCo.
"""
from __future__ import annotations

import numpy as np

from tacit_pipeline.common.tasks import TaskSet, scene_table
from tacit_pipeline.sim.families import (
    BIMANUAL_SCENES,
    BIMANUAL_TASKS,
    GRID_SCENES,
    GRID_TASKS,
    PAIR_SCENES,
    SINGLE_TASKS,
    scene,
)
from tacit_pipeline.sim.rules import (
    cube_base_pose,
    first_confirmed,
    given_receptacle_xy,
    in_basket,
    jug_in_basket,
    stacked,
    success_frames,
    target_xy,
    transfer_frames,
)
from tacit_pipeline.sim.task_config import TaskConfig

# ball and peg stages (ours: the paper scores its real ball and peg trials from video, by stage; the simulator
# knows every pose, so each stage is a rule over the trial's truth, which the policy never sees)
BALL_STAGES = ("touched", "grasped", "lifted", "over_basket", "released_inside", "placed")
PEG_STAGES = ("touched", "grasped", "lifted", "moved", "above_hole", "inserted")
# every family's stage names, in the order a trial progresses through them
SCENE_STAGES: dict[str, tuple[str, ...]] = {
    "ball": BALL_STAGES, "peg": PEG_STAGES, "fruit": ("orange_lifted", "lime_lifted"),
    "cube": ("cube1_lift_or_stack", "cube1_stack", "cube2_lift_or_stack"), "peg_grid": ("peg_moved",),
    "handover": ("jug_lifted", "transferred", "in_basket"),
}
# the stage that is the family's success rule
SCENE_SUCCESS_STAGE: dict[str, str] = {"ball": BALL_STAGES[-1], "peg": PEG_STAGES[-1]}
# the stages a failed trial's "last stage reached" is read along (peg's "moved", Table VI's displacement measure,
# is counted beside the chain: a lift always moves the peg, a push moves it without a grasp)
SCENE_CHAINS: dict[str, tuple[str, ...]] = {**SCENE_STAGES, "peg": tuple(s for s in PEG_STAGES if s != "moved")}
# the stage(s) that mean the hand has secured an object (any of them): the paper's failure categories split
# post-arrival failures there (peg_grid's only stage is Table V's displacement, its closest to a secured peg)
SCENE_SECURED: dict[str, tuple[str, ...]] = {
    "ball": ("grasped",), "peg": ("grasped",), "fruit": ("orange_lifted", "lime_lifted"),
    "cube": ("cube1_lift_or_stack",), "peg_grid": ("peg_moved",), "handover": ("jug_lifted",),
}
# the same per registered task (live views of the task registry)
TASK_STAGES = scene_table(SCENE_STAGES)
SUCCESS_STAGES = scene_table(SCENE_SUCCESS_STAGE)
STAGE_CHAINS = scene_table(SCENE_CHAINS)
SECURED_STAGES = scene_table(SCENE_SECURED)
STAGE_TASKS = TaskSet(PAIR_SCENES + GRID_SCENES + BIMANUAL_SCENES)  # Table V's tasks with stage metrics, and handover


def displaced_frames(positions, threshold: float) -> np.ndarray:
    """Per frame (T,) bool "moved" (ours; Table VI "peg moved"): the 3-D displacement of an object from its
    first position exceeds ``threshold`` (``TaskConfig.moved_threshold``) in that frame. ``positions (T, 3)``."""
    o = np.asarray(positions, dtype=np.float64)
    if o.ndim != 2 or o.shape[1] != 3 or o.shape[0] == 0:
        raise ValueError(f"field 'obj': expected a non-empty (T, 3) array, got {o.shape}")
    return np.linalg.norm(o - o[0], axis=-1) > threshold


def fruit_stages(objects: np.ndarray, cfg: TaskConfig) -> dict[str, bool]:
    """Fruit stage metrics of Table V (Paper §IV-D): each fruit lifted (its centre risen
    ``fruit_lift_height`` above its first-frame height, or contained in the basket) at any
    frame, counted independently so either order counts. ``objects`` (T, 2, 7)."""
    o = np.asarray(objects, float)
    out = {}
    for k, stage in enumerate(SCENE_STAGES["fruit"]):  # orange_lifted, lime_lifted: objects 0 and 1
        risen = o[:, k, 2] - o[0, k, 2] > cfg.fruit_lift_height
        inside = np.array([in_basket(p, cfg) for p in o[:, k]])
        out[stage] = bool(np.any(risen | inside))
    return out


def cube_stages(objects: np.ndarray, cfg: TaskConfig) -> dict[str, bool]:
    """Cube stage metrics of Table V (Paper §IV-D), sequential: "lift 1 or stack" (cube 1
    raised by over ``cube_lift_height`` or stacked on the base), "stack 1" (cube 1 stacked on
    the base), "lift 2 or stack" (cube 2 raised by over ``cube_lift_height`` or stacked on
    cube 1, at or after a frame where cube 1 is stacked: the second-cube stage requires the
    first stack). ``objects`` (T, 2, 7). A successful rollout passes all three."""
    o = np.asarray(objects, float)
    base = cube_base_pose(cfg)
    stack1 = np.array([stacked(base, p, cfg, cfg.cube_base_half) for p in o[:, 0]])
    lift1 = o[:, 0, 2] - o[0, 0, 2] > cfg.cube_lift_height
    lift2 = (o[:, 1, 2] - o[0, 1, 2] > cfg.cube_lift_height) | np.array([stacked(a, b, cfg) for a, b in o[:, :2]])
    after_stack1 = np.maximum.accumulate(stack1)
    return {"cube1_lift_or_stack": bool(np.any(lift1 | stack1)), "cube1_stack": bool(np.any(stack1)),
            "cube2_lift_or_stack": bool(np.any(lift2 & after_stack1))}


def handover_stages(objects: np.ndarray, contacts: np.ndarray, basket_xy, cfg: TaskConfig) -> dict[str, bool]:
    """Handover stage metrics (Paper §IV "Simulation"; sequential, ours): "jug lifted" (its centre over
    ``jug_lift_height`` above the first frame's), "transferred" (a confirmed transfer), "in basket" (the jug
    inside the basket at or after the confirmed transfer)."""
    o = np.asarray(objects, float)
    t0 = first_confirmed(transfer_frames(o, contacts, cfg), cfg.transfer_hold_steps)
    inside = t0 >= 0 and any(jug_in_basket(p, basket_xy, cfg) for p in o[t0:, 0])
    return {"jug_lifted": bool(np.any(o[:, 0, 2] - o[0, 0, 2] > cfg.jug_lift_height)), "transferred": t0 >= 0,
            "in_basket": bool(inside)}


def peg_grid_stages(objects: np.ndarray, cfg: TaskConfig) -> dict[str, bool]:
    """Peg grid stage metric of Table V (Paper §IV-D "peg displacement"): "peg moved", the peg's 3-D
    displacement from the first frame over ``moved_threshold`` at some frame (``displaced_frames``), the same
    rule as the trial summary's ``moved`` column (``evaluation.metrics.object_moved``)."""
    return {"peg_moved": bool(displaced_frames(np.asarray(objects, float)[:, 0, :3], cfg.moved_threshold).any())}


def reached_frames(flags) -> np.ndarray:
    """Per frame (T,) bool "reached by this frame": True from the first true flag on."""
    return np.logical_or.accumulate(np.asarray(flags, bool))


def sequential_stages(now: dict[str, np.ndarray], chain: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Stages reached in order (ours): stage k is reached by frame t when its rule ``now[k]`` holds at some frame
    s <= t at which stage k - 1 is already reached (the first stage needs no predecessor). Per-frame (T,) flags."""
    out, prev = {}, None
    for name in chain:
        f = np.asarray(now[name], bool)
        out[name] = reached_frames(f if prev is None else f & prev)
        prev = out[name]
    return out


def grasp_frames(heights: np.ndarray, contacts: np.ndarray, cfg: TaskConfig) -> np.ndarray:
    """Per frame (T,) bool "grasped now" (ours): a hand touches a movable object (``contacts`` (T,) or
    (T, arms), simulator contacts) while an object's centre is over ``grasp_rise`` above its first-frame
    height, i.e. off the table and in the hand. ``heights`` (T,) or (T, K): the objects' centre heights."""
    h = np.asarray(heights, float)
    h = h.reshape(len(h), -1)
    c = np.asarray(contacts, bool)
    c = c.reshape(len(c), -1).any(axis=1) if c.ndim > 1 else c
    return c & (np.max(h - h[:1], axis=1) > cfg.grasp_rise)


def _single_inputs(task: str, objects, contacts, tactile, speeds):
    """Validated (T, 1, 7) poses and (T,) contact, tactile and speed arrays of a ball / peg trajectory."""
    o = np.asarray(objects, float)
    o = o[:, None] if o.ndim == 2 else o
    if o.ndim != 3 or o.shape[1:] != (1, 7) or len(o) == 0:
        raise ValueError(f"sim {task}: field objects: expected a non-empty (T, 1, 7) trajectory, got {o.shape}")
    T = len(o)
    out = [o]
    for name, v, what in (("contacts", contacts, "hand-object contact"), ("tactile", tactile, "tactile activation"),
                          ("speeds", speeds, "object speed")):
        if v is None:
            raise ValueError(f"sim {task}: field {name}: expected ({T},) per-step {what}, got None")
        a = np.asarray(v, float if name == "speeds" else bool)
        a = a.reshape(T, -1).any(axis=1) if name == "contacts" and a.ndim == 2 and len(a) == T else a
        if a.shape != (T,):
            raise ValueError(f"sim {task}: field {name}: expected ({T},) per-step {what}, got {a.shape}")
        out.append(a)
    return out


def ball_stage_frames(objects, contacts, tactile, speeds, cfg: TaskConfig) -> dict[str, np.ndarray]:
    """Ball stages (ours; Paper §IV-D scores the real ball from video), per frame (T,) "reached by this frame":
    touched (first tactile activation, ``tactile`` (T,) any valid taxel below the activation depth), grasped
    (``grasp_frames``), lifted (centre over ``stage_lift_height`` above its start), over_basket (lifted with the
    centre within ``over_basket_radius`` of the basket centre in xy), released_inside (the centre inside the
    basket volume, ``in_basket``, with no hand contact), each at or after the one before (``sequential_stages``);
    placed is the success rule itself (``success_frames``: inside the basket, quasi-static, held). ``objects``
    (T, 1, 7) truth poses, ``contacts`` (T,) hand touching the ball, ``speeds`` (T,) ball speed (m/s)."""
    o, contact, touch, speed = _single_inputs("ball", objects, contacts, tactile, speeds)
    p = o[:, 0]
    lifted = p[:, 2] - p[0, 2] > cfg.stage_lift_height
    near = np.linalg.norm(p[:, :2] - np.asarray(cfg.basket_center_xy), axis=1) <= cfg.over_basket_radius
    inside = np.array([in_basket(q, cfg) for q in p])
    now = {"touched": touch, "grasped": grasp_frames(p[:, 2], contact, cfg), "lifted": lifted,
           "over_basket": lifted & near, "released_inside": inside & ~contact}
    out = sequential_stages(now, BALL_STAGES[:-1])
    out["placed"] = success_frames("ball", o, speed, cfg)
    return out


def peg_stage_frames(objects, contacts, tactile, speeds, cfg: TaskConfig) -> dict[str, np.ndarray]:
    """Peg stages (ours; Paper §IV-D scores the real peg from video), per frame (T,) "reached by this frame":
    touched, grasped, lifted as the ball's (``ball_stage_frames``), above_hole (lifted with the centre over the
    hole's opening: within ``fixture_hole_half`` of the hole centre along x and y), each at or after the one
    before; moved is Table VI's "peg moved" (``displaced_frames`` over ``moved_threshold``, the trial summary's
    ``moved``), counted on its own; inserted is the success rule itself (``success_frames``)."""
    o, contact, touch, speed = _single_inputs("peg", objects, contacts, tactile, speeds)
    p = o[:, 0]
    lifted = p[:, 2] - p[0, 2] > cfg.stage_lift_height
    over = np.all(np.abs(p[:, :2] - target_xy("peg", cfg)) < cfg.fixture_hole_half, axis=1)
    now = {"touched": touch, "grasped": grasp_frames(p[:, 2], contact, cfg), "lifted": lifted,
           "above_hole": lifted & over}
    out = sequential_stages(now, STAGE_CHAINS["peg"][:-1])
    out["moved"] = reached_frames(displaced_frames(p[:, :3], cfg.moved_threshold))
    out["inserted"] = success_frames("peg", o, speed, cfg)
    return {k: out[k] for k in PEG_STAGES}


def stage_frames(task: str, objects, cfg: TaskConfig, contacts=None, tactile=None,
                 speeds=None) -> dict[str, np.ndarray]:
    """Ball / peg: per-frame (T,) "reached by this frame" flags of every stage (``ball_stage_frames``,
    ``peg_stage_frames``), from per-step arrays alone (a trial log carries them)."""
    s = scene(task)
    if task not in SINGLE_TASKS:
        raise ValueError(f"sim {task}: field task: per-frame stage rules exist for {SINGLE_TASKS}")
    fn = ball_stage_frames if s == "ball" else peg_stage_frames
    return fn(objects, contacts, tactile, speeds, cfg)


def stage_metrics(task: str, objects: np.ndarray, cfg: TaskConfig, contacts=None, basket_xy=None, tactile=None,
                  speeds=None) -> dict[str, bool]:
    """Stage metrics of a task over a trajectory (T, K, 7): a stage counts when reached at some frame. Table V's
    (fruit, cube, peg_grid); handover (``handover_stages``) also needs ``contacts`` (T, 2) and ``basket_xy`` (2,);
    ball and peg (``stage_frames``) need ``contacts`` (T,), ``tactile`` (T,) and ``speeds`` (T,)."""
    s = scene(task)
    if task not in TASK_STAGES:
        raise ValueError(f"sim {task}: field task: stage metrics exist for {tuple(TASK_STAGES)}")
    if task in SINGLE_TASKS:
        return {k: bool(v[-1]) for k, v in stage_frames(task, objects, cfg, contacts, tactile, speeds).items()}
    if task in BIMANUAL_TASKS:
        if contacts is None:
            raise ValueError("sim handover: field contacts: expected (T, 2) per-hand jug contact, got None")
        return handover_stages(objects, contacts, given_receptacle_xy(task, basket_xy), cfg)
    if task in GRID_TASKS:
        return peg_grid_stages(objects, cfg)
    return fruit_stages(objects, cfg) if s == "fruit" else cube_stages(objects, cfg)
