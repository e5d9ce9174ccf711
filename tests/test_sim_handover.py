"""The bimanual handover (Paper §IV "Simulation": "two arms with two hands; five jug and two
basket positions; 46-D state and action", success "confirmed transfer followed by basket
containment"): the two-arm model, the configurations, the success rule and stage metrics on
hand-built trajectories, the rate and θ_on owners."""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from tacit_pipeline.common.tasks import PAPER_SIM_THETA_ON
from tacit_pipeline.labels.contact import task_event_config
from tacit_pipeline.sim.camera import CameraConfig
from tacit_pipeline.sim.config import SimConfig
from tacit_pipeline.sim.env import SimEnv
from tacit_pipeline.sim.robot import ARM_PREFIXES, JOINT_NAMES, arm_joint_names
from tacit_pipeline.sim.tasks import (
    HELDOUT,
    PLACEMENTS,
    TASKS,
    endpoint_ok,
    scene_xml,
    stage_metrics,
    success_over,
    surface_distance,
    task_arms,
)

CFG = SimConfig().task
UP = [1.0, 0.0, 0.0, 0.0]
BASKET = np.asarray(CFG.handover_basket_centers[0])


def small_config() -> SimConfig:
    return SimConfig(handover_camera=CameraConfig(width=64, height=36, eye=(0.55, -0.85, 0.62),
                                                  target=(0.55, 0.0, 0.08)))


def test_two_arm_model_structure():
    env = SimEnv("handover", small_config())
    m = env.model
    assert task_arms("handover") == 2 and all(task_arms(t) == 1 for t in TASKS if t != "handover")
    assert m.nu == 46 and env.n_action == 46
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu)]
    assert names == [f"{p}a_{n}" for p in ARM_PREFIXES for n in JOINT_NAMES]
    assert arm_joint_names(2)[:23] == tuple("a0_" + n for n in JOINT_NAMES)
    for p in ARM_PREFIXES:
        for site in ("palm", "thumb_pad", "index_pad", "middle_pad", "ring_tip"):
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, p + site) >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "palm") < 0  # no unprefixed robot
    f = env.reset(0, 0)
    assert f["robot/state"].shape == (46,) and f["robot/fingertip_poses"].shape == (8, 4, 4)
    assert f["robot/palm_pose"].shape == (2, 4, 4) and f["tactile/depth"].shape == (6, 20, 15)
    assert env.tactile.sensor_to_fingertip.shape == (6, 4, 4)
    palms = env.palm_poses()[:, :3, 3]
    assert palms[0, 0] < 0.55 < palms[1, 0]  # the two hands on either side of the table centre
    assert np.allclose(env.receptacle_xy(), PLACEMENTS["handover"][0, 1])
    assert not env.hand_contacts().any()
    with pytest.raises(ValueError, match="expected \\(46,\\)"):
        env.step(np.zeros(23))
    f = env.step(f["robot/state"].astype(float))
    assert f["robot/state"].shape == (46,)


def test_other_scenes_keep_one_unprefixed_arm():
    for t in TASKS:
        if t == "handover":
            continue
        xml = scene_xml(t, SimConfig().for_task(t))
        assert 'name="a0_' not in xml and '<body name="link0" gravcomp="1">' in xml


def test_configurations_rate_theta_camera():
    p, h = PLACEMENTS["handover"], HELDOUT["handover"]
    assert p.shape == (10, 2, 2) and h.shape == (8, 2, 2)
    assert len({tuple(r) for r in p[:, 0]}) == 5 and len({tuple(r) for r in p[:, 1]}) == 2
    assert np.all(p[:, 0, 0] < 0.55) and np.all(p[:, 1, 0] > 0.55)  # jug on arm 0's side, basket on arm 1's
    cfg = SimConfig().for_task("handover")
    assert cfg.fps == 30.0 and cfg.camera.eye == SimConfig().handover_camera.eye
    assert SimConfig().for_task("ball").camera.eye == SimConfig().camera.eye
    assert task_event_config("handover").theta_on == PAPER_SIM_THETA_ON


def _trajectory(transfer: int, inside: int, hand0_after: bool = False):
    """A hand-built handover: lifted by hand 0, held by both, hand 1 alone for ``transfer`` frames, then
    ``inside`` frames resting in the basket."""
    objects, contacts = [], []
    rest = [0.40, 0.10, CFG.jug_half_height] + UP
    up = [0.55, 0.0, 0.25] + UP
    for _ in range(5):
        objects.append(rest), contacts.append([False, False])
    for _ in range(10):
        objects.append(up), contacts.append([True, False])
    for _ in range(10):
        objects.append(up), contacts.append([True, True])
    for _ in range(transfer):
        objects.append(up), contacts.append([hand0_after, True])
    for _ in range(inside):
        objects.append(list(BASKET) + [CFG.basket_wall_thickness + CFG.jug_half_height] + UP)
        contacts.append([False, False])
    o = np.asarray(objects, float)[:, None]
    return o, np.zeros(len(o)), np.asarray(contacts)


def test_success_rule_and_stages():
    hold = CFG.transfer_hold_steps
    o, v, c = _trajectory(hold, CFG.success_hold_steps)
    assert success_over("handover", o, v, CFG, BASKET, contacts=c)
    assert stage_metrics("handover", o, CFG, contacts=c, basket_xy=BASKET) == {
        "jug_lifted": True, "transferred": True, "in_basket": True}
    # a transfer one frame short is not confirmed: containment alone does not succeed
    o, v, c = _trajectory(hold - 1, CFG.success_hold_steps)
    assert not success_over("handover", o, v, CFG, BASKET, contacts=c)
    assert stage_metrics("handover", o, CFG, contacts=c, basket_xy=BASKET)["transferred"] is False
    # hand 0 never lets go: no transfer
    o, v, c = _trajectory(2 * hold, CFG.success_hold_steps, hand0_after=True)
    assert not success_over("handover", o, v, CFG, BASKET, contacts=c)
    # containment too short, or not quasi-static
    o, v, c = _trajectory(hold, CFG.success_hold_steps - 1)
    assert not success_over("handover", o, v, CFG, BASKET, contacts=c)
    o, v, c = _trajectory(hold, 20)
    assert not success_over("handover", o, v + 1.0, CFG, BASKET, contacts=c)
    # the other basket position is not this one
    assert endpoint_ok("handover", o[-1], CFG, BASKET)
    assert not endpoint_ok("handover", o[-1], CFG, CFG.handover_basket_centers[1])
    with pytest.raises(ValueError, match="contacts"):
        success_over("handover", o, v, CFG, BASKET)


def test_jug_surface_distance():
    pose = np.array([0.4, 0.1, CFG.jug_half_height] + UP)
    pts = np.array([[0.4 + CFG.jug_radius, 0.1, 0.05], [0.4, 0.1, 2 * CFG.jug_half_height + 0.01],
                    [0.4 + CFG.jug_handle_offset + CFG.jug_handle_half[0], 0.1, 0.1]])
    assert np.allclose(surface_distance("handover", pose, pts, CFG), [0.0, 0.01, 0.0], atol=1e-9)


@pytest.mark.slow
def test_expert_demo_is_a_valid_two_arm_episode_with_labels_per_hand(tmp_path):
    """One full scripted handover (small camera): success with a confirmed transfer, an arms = 2 episode
    that passes validation, and the label chain's events and supervision on both hands, each hand's
    supervised frames before that hand's contact."""
    from tacit_pipeline.episodes.format import read_episode, write_episode
    from tacit_pipeline.episodes.validate import validate_episode
    from tacit_pipeline.labels.observation import ObservationConfig, episode_labels
    from tacit_pipeline.sim.expert import generate_demo

    ep = generate_demo("handover", 4, 0, small_config())
    assert ep.arms == 2 and ep.fps == 30.0 and ep.state.shape[1] == 46 and ep.action.shape[1] == 46
    assert ep.attrs["success"] and ep.attrs["transferred"]
    assert ep.attrs["stages"] == {"jug_lifted": True, "transferred": True, "in_basket": True}
    assert np.allclose(ep.attrs["basket_xy"], PLACEMENTS["handover"][4, 1])
    assert list(ep.sensor_arm()) == [0, 0, 0, 1, 1, 1]
    path = write_episode(tmp_path, ep)
    assert validate_episode(path) == []
    ep = read_episode(path)
    cfg = ObservationConfig()
    lb = episode_labels(ep, dataclasses.replace(cfg, events=task_event_config("handover", cfg.events)))
    assert lb.arms == 2 and all(len(lb.events[h]) >= 1 for h in range(2))
    first = [lb.events[h][0].start for h in range(2)]
    assert first[0] < first[1]  # hand 0 grasps the jug before hand 1 takes it
    for h in range(2):
        sup = np.flatnonzero(lb.tacit_mask[h])
        assert len(sup) > 0 and sup.min() < first[h]  # supervision before the hand's first contact
        # every supervised frame of a hand precedes that hand's next contact, the event supervising it
        assert all(lb.events[h][lb.index[h, t]].start > t for t in sup)
    # the 46-D actions replayed open loop reproduce the demonstration
    from tacit_pipeline.sim.replay import replay_episode

    r = replay_episode(ep, small_config())
    assert r.replayed_success and r.object_error_final_mm < 5.0
