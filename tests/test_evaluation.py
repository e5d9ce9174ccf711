"""Diagnostics of §IV-D on hand-built trajectories whose answers are known."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.metrics import EvalConfig
from tacit_pipeline.evaluation.slopes import cluster_bootstrap_counts, tracking_slope, tracking_slopes

FPS = 20


def _line(n, start, end):
    return np.linspace(start, end, n)


def _path_with_approach(d_min, t_min, n=601):
    """Palm that is far from an object at the origin except at time ``t_min``, where it is
    ``d_min`` away (3-D, along a diagonal)."""
    time = np.arange(n) / FPS
    obj = np.zeros((n, 3))
    palm = np.tile([0.5, 0.5, 0.5], (n, 1))
    k = int(round(t_min * FPS))
    palm[k] = np.array([1.0, 1.0, 1.0]) / np.sqrt(3) * d_min
    return time, palm, obj


@pytest.mark.parametrize("d, t, expected", [(0.149, 5.0, True), (0.151, 5.0, False),
                                            (0.100, 11.9, True), (0.100, 12.1, False)])
def test_reach_radius_and_window(d, t, expected):
    assert ev.reach(*_path_with_approach(d, t)) is expected


def test_reach_uses_time_from_trial_start_and_validates():
    time, palm, obj = _path_with_approach(0.1, 11.9)
    assert ev.reach(time + 100.0, palm, obj)  # absolute clock offset does not matter
    with pytest.raises(ValueError, match="palm"):
        ev.reach(time, palm[:, :2], obj)


def test_min_fingertip_distance_over_window_and_tips():
    n = 400
    time = np.arange(n) / FPS
    obj = np.tile([0.2, 0.0, 0.0], (n, 1))
    tips = np.tile(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]), (n, 1, 1))
    tips[100, 2] = [0.2, 0.0, 0.07]  # middle tip 70 mm away at 5 s
    tips[300, 0] = [0.2, 0.0, 0.01]  # thumb 10 mm away at 15 s: outside the window
    assert ev.min_fingertip_distance(time, tips, obj) == pytest.approx(0.07)
    assert ev.min_fingertip_distance(time, tips, obj, EvalConfig(reach_window=20.0)) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="tips"):
        ev.min_fingertip_distance(time, tips[:, :2], obj)


def test_failure_phase_and_closest_approach():
    assert ev.failure_phase(True, True) == "success"
    assert ev.failure_phase(False, False) == "pre-arrival"
    assert ev.failure_phase(True, False) == "post-arrival"
    palm = np.array([[1.0, 0, 0], [0.3, 0.2, 0.1], [0.5, 0, 0]])
    np.testing.assert_allclose(ev.closest_approach(palm, [0.3, 0.2, 0.0]), [0.3, 0.2, 0.1])
    with pytest.raises(ValueError, match="located"):
        ev.closest_approach(palm, np.zeros((3, 3)))  # a point, not a trajectory


def _carried_trial(trial, start, seed=1):
    """A trial whose palm comes to 90 mm above the ball at its start (t = 2 s), then carries it 300 mm away,
    riding 80 mm above it: nearer the moving ball than it ever was at the approach."""
    rows = []
    for k in range(60):
        t = 0.1 * k
        if t < 2.0:  # approach from 400 mm above
            obj, palm = start, start + [0, 0, 0.09 + 0.31 * (2.0 - t) / 2.0]
        elif t < 3.0:  # at the ball
            obj, palm = start, start + [0, 0, 0.09]
        else:  # carried: ball and palm move together, 80 mm apart
            d = min(1.0, (t - 3.0) / 2.0) * np.array([-0.3, 0.0, 0.1])
            obj, palm = start + d, start + d + [0, 0, 0.08]
        row = dict(task="ball", split="primary", policy="tacit", seed=seed, trial=trial, placement=0, session=0,
                   step=k, time=t, tactile_active=False, success=False)
        for name, v in (("palm", palm), ("obj", obj), ("tip0", palm), ("tip1", palm), ("tip2", palm)):
            row.update({f"{name}_{a}": v[i] for i, a in enumerate("xyz")})
        rows.append(row)
    return rows


def test_closest_approach_is_taken_against_the_located_start_not_the_carried_object():
    """Paper §IV-D: q_j is the palm at closest approach to o_j, the per-placement median of the object's located
    start position. Against the moving ball (the rule before) the carrying frames win (80 mm < 90 mm), and q would
    sit 300 mm from where the ball was."""
    start = np.array([0.5, 0.0, 0.05])
    log = pd.DataFrame(_carried_trial(0, start) + _carried_trial(1, start + [0.01, 0.0, 0.0]))
    s = ev.summarise_trials(log)
    # o_j: the median of the two first-frame positions, x 0.505; q at the approach (t in [2, 3] s), not carrying
    np.testing.assert_allclose(s["o_x"], [0.505, 0.505])
    np.testing.assert_allclose(s["q_x"], [0.5, 0.51], atol=1e-9)
    np.testing.assert_allclose(s["off_x"], [-0.005, 0.005], atol=1e-9)  # q minus o_j
    assert set(s["approach_rule"]) == {ev.APPROACH_RULE}
    g = log[log["trial"] == 0]
    palm, obj = (g[[f"{p}_{a}" for a in "xyz"]].to_numpy() for p in ("palm", "obj"))
    old = int(np.argmin(np.linalg.norm(palm - obj, axis=1)))  # the old rule: the moving object
    assert g["time"].iloc[old] >= 3.0 and abs(palm[old, 0] - 0.5) > 0.1
    assert 2.0 <= g["time"].iloc[ev.closest_approach_index(palm, [0.505, 0.0, 0.05])] <= 3.0  # at the ball


def test_held_success_and_object_moved():
    crit = np.zeros(30, bool)
    crit[3:12] = True  # 9 steps: not enough
    assert not ev.held_success(crit)
    crit[15:25] = True  # 10 steps
    assert ev.held_success(crit)
    obj = np.zeros((10, 3))
    assert not ev.object_moved(obj)
    obj[6, 0] = 0.021
    assert ev.object_moved(obj)


# ---------------------------------------------------------------- tracking slope

PLACE_X = np.array([0.40, 0.45, 0.50, 0.55, 0.60])


def _trials(q_of_o, per_placement=6, noise=0.004, seed=0):
    rng = np.random.default_rng(seed)
    pl = np.repeat(np.arange(5), per_placement)
    o = PLACE_X[pl]
    q = q_of_o(o) + rng.normal(0, noise, o.size)
    return q, o, pl


def test_slope_one_for_a_hand_that_follows_the_object():
    q, o, pl = _trials(lambda o: o + 0.03)
    r = tracking_slope(q, o, pl, EvalConfig(n_resamples=2000))
    assert r.beta == pytest.approx(1.0, abs=0.05) and r.alpha == pytest.approx(0.03, abs=0.03)
    assert r.contains_one and not r.contains_zero and r.ci_low < r.beta < r.ci_high
    assert r.n_placements == 5 and r.n_trials == 30


def test_slope_zero_for_a_hand_that_goes_to_a_fixed_point():
    q, o, pl = _trials(lambda o: np.full_like(o, 0.52))
    r = tracking_slope(q, o, pl, EvalConfig(n_resamples=2000))
    assert r.beta == pytest.approx(0.0, abs=0.05) and r.alpha == pytest.approx(0.52, abs=0.03)
    assert r.contains_zero and not r.contains_one


def test_exact_fit_has_degenerate_free_point_interval_and_is_seeded():
    o = np.repeat(PLACE_X, 2)
    pl = np.repeat(np.arange(5), 2)
    r = tracking_slope(2 * o - 0.1, o, pl)
    assert r.beta == pytest.approx(2.0) and r.ci_low == pytest.approx(2.0) and r.ci_high == pytest.approx(2.0)
    assert r.n_degenerate > 0  # draws of one placement only have no slope and are dropped
    q, o, pl = _trials(lambda o: o)
    assert tracking_slope(q, o, pl, EvalConfig(seed=3)) == tracking_slope(q, o, pl, EvalConfig(seed=3))


def test_bootstrap_resamples_whole_placements():
    counts = cluster_bootstrap_counts(5, EvalConfig(n_resamples=500))
    assert counts.shape == (500, 5) and (counts.sum(axis=1) == 5).all()  # 5 whole placements each
    # an explicit check on a tiny design: the interval equals the percentile of slopes refit
    # on the trials of the drawn placements (all trials of a drawn placement, none split)
    cfg = EvalConfig(n_resamples=300, seed=11)
    q, o, pl = _trials(lambda o: 0.5 * o, per_placement=3, noise=0.01)
    slopes = []
    for row in cluster_bootstrap_counts(5, cfg):
        idx = np.concatenate([np.tile(np.flatnonzero(pl == p), c) for p, c in enumerate(row)])
        if np.ptp(o[idx]) > 0:
            slopes.append(np.polyfit(o[idx], q[idx], 1)[0])
    r = tracking_slope(q, o, pl, cfg)
    np.testing.assert_allclose([r.ci_low, r.ci_high], np.percentile(slopes, [2.5, 97.5]), rtol=1e-9)


def test_duplicating_trials_does_not_shrink_the_placement_interval():
    cfg = EvalConfig(n_resamples=2000, seed=5)
    q, o, pl = _trials(lambda o: 0.7 * o, per_placement=2, noise=0.02, seed=2)
    base = tracking_slope(q, o, pl, cfg)
    k = 10  # every trial repeated ten times: more rows, no new placements
    dup = tracking_slope(np.repeat(q, k), np.repeat(o, k), np.repeat(pl, k), cfg)
    assert dup.beta == pytest.approx(base.beta)
    assert (dup.ci_low, dup.ci_high) == pytest.approx((base.ci_low, base.ci_high))

    def trial_bootstrap_width(q, o):  # the wrong unit, for contrast
        rng = np.random.default_rng(0)
        b = [np.polyfit(o[i], q[i], 1)[0] for i in rng.integers(0, q.size, (2000, q.size)) if np.ptp(o[i]) > 0]
        return np.subtract(*np.percentile(b, [97.5, 2.5]))

    assert trial_bootstrap_width(np.repeat(q, k), np.repeat(o, k)) < 0.5 * trial_bootstrap_width(q, o)


def test_slope_input_errors():
    with pytest.raises(ValueError, match="placement"):
        tracking_slope(np.ones(4), np.arange(4.0), np.zeros(4))
    with pytest.raises(ValueError, match="shapes"):
        tracking_slope(np.ones(4), np.arange(3.0), np.zeros(4))


# ---------------------------------------------------------------- attention


def test_attention_frames_cut_at_first_activation_and_window():
    n = 300  # 15 s
    time = np.arange(n) / FPS
    obj = np.zeros((n, 3))
    cen = np.tile([0.03, 0.0, 0.04], (n, 1))  # 50 mm from the object
    peak = np.tile([0.0, 0.02, 0.0], (n, 1))  # 20 mm
    active = np.zeros(n, bool)
    active[100:] = True  # first activation at 5 s
    ce, pe = ev.attention_error(time, obj, cen, peak, active)
    assert ce.size == 100 and pe.size == 100  # frames 0..99, strictly before activation
    np.testing.assert_allclose(ce, 0.05)
    np.testing.assert_allclose(pe, 0.02)
    never = np.zeros(n, bool)
    keep = ev.attention_frames(time, never)
    assert keep.sum() == 181 and keep[180] and not keep[181]  # t <= 9.0 s
    cen2 = cen.copy()
    cen2[1::2] = np.nan  # policy called only on some frames
    ce, _ = ev.attention_error(time, obj, cen2, peak, never)
    assert ce.size == 91


# ---------------------------------------------------------------- trial logs


def make_log(task="ball", policy="tacit", seed=1, follow=True, reach_at=None, success=False, n=241,
             placements=range(5), reps=2, touch=None, attention=True):
    """Trial log in the INTERFACES.md schema: the object sits at the placement; the palm
    either follows it (ending 20 mm beside and 80 mm above it) or goes to a fixed point,
    descending vertically onto its target, so closest approach is the end of the descent."""
    rows = []
    trial = 0
    for p in placements:
        for r in range(reps):
            obj0 = np.array([PLACE_X[p], -0.1 + 0.03 * p, 0.05]) + 0.001 * r
            target = obj0 + [0.02, 0, 0.08] if follow else np.array([0.5, 0.0, 0.13])
            for k in range(n):
                t = k / FPS
                w = min(1.0, t / 6.0)
                palm = target + [0, 0, 0.3 * (1 - w)]
                if reach_at is not None:
                    palm = obj0 + [0.5, 0, 0] if t < reach_at else obj0 + [0.1, 0, 0]
                row = dict(task=task, policy=policy, seed=seed, trial=trial, placement=p, session=r,
                           step=k, time=t, tactile_active=touch is not None and k >= touch, success=success)
                for name, v in (("palm", palm), ("obj", obj0), ("tip0", palm), ("tip1", palm + 0.01), ("tip2",
                                                                                                       palm - 0.01)):
                    row.update({f"{name}_{a}": v[i] for i, a in enumerate("xyz")})
                c = obj0 + [0, 0, 0.03] if attention else np.full(3, np.nan)
                pk = obj0 + [0.01, 0, 0] if attention else np.full(3, np.nan)
                row.update({f"attn_centroid_{a}": c[i] for i, a in enumerate("xyz")})
                row.update({f"attn_peak_{a}": pk[i] for i, a in enumerate("xyz")})
                rows.append(row)
            trial += 1
    return pd.DataFrame(rows)


def test_summarise_trials_known_values():
    s = ev.summarise_trials(make_log(follow=True))
    assert len(s) == 10 and s["reach"].all() and (s["phase"] == "post-arrival").all()
    np.testing.assert_allclose(s["q_x"] - s["obj0_x"], 0.02, atol=1e-9)
    np.testing.assert_allclose(s["o_x"], PLACE_X[s["placement"]] + 0.0005)  # median of the two reps
    np.testing.assert_allclose(s["off_x"], s["q_x"] - s["o_x"], atol=1e-12)  # q minus the located o_j
    np.testing.assert_allclose(s["off_x"], 0.02 + np.where(s["session"] == 0, -0.0005, 0.0005), atol=1e-9)
    np.testing.assert_allclose(s["min_tip_distance"], np.linalg.norm([0.01, -0.01, 0.07]))  # tip2 at rest
    late = ev.summarise_trials(make_log(reach_at=12.5, n=300))
    assert not late["reach"].any() and (late["phase"] == "pre-arrival").all()
    with pytest.raises(ValueError, match="palm_x"):
        ev.summarise_trials(make_log().drop(columns="palm_x"))


def test_tracking_slopes_on_logs():
    cfg = EvalConfig(n_resamples=1000)
    log = pd.concat([make_log(policy="tacit", follow=True), make_log(policy="a2_vt_fusion", follow=False)])
    sl = tracking_slopes(log, cfg).set_index(["policy", "axis"])
    assert sl.loc[("tacit", "x"), "beta"] == pytest.approx(1.0, abs=1e-6)
    assert sl.loc[("tacit", "y"), "contains_one"]
    assert sl.loc[("a2_vt_fusion", "x"), "beta"] == pytest.approx(0.0, abs=1e-6)
    assert sl.loc[("a2_vt_fusion", "y"), "contains_zero"] and not sl.loc[("a2_vt_fusion", "y"), "contains_one"]
    one = tracking_slopes(make_log(placements=[2]), cfg)
    assert one["beta"].isna().all()


def test_attention_error_summary_per_policy_seed():
    log = pd.concat([make_log(seed=1, touch=40), make_log(seed=2, touch=None, n=220),
                     make_log(policy="a2_vt_fusion", attention=False)])
    s = ev.attention_error_summary(log).set_index(["policy", "seed"])
    assert list(s.index) == [("tacit", 1), ("tacit", 2)]  # no attention -> omitted
    assert s.loc[("tacit", 1), "n_frames"] == 10 * 40
    assert s.loc[("tacit", 2), "n_frames"] == 10 * 181
    assert s.loc[("tacit", 1), "peak_median"] == pytest.approx(0.01)
    assert s.loc[("tacit", 1), "centroid_median"] == pytest.approx(0.03)


def test_summary_errors_name_the_trial_and_horizon_cuts_the_log():
    log = make_log(placements=[0], reps=1)
    with pytest.raises(ValueError, match=r"trial \{'task': 'ball'.*'trial': 0\}: field 'time'"):
        ev.summarise_trials(log, EvalConfig(reach_window=-1.0))  # no frame inside the window
    s = ev.summarise_trials(make_log(placements=[0], reps=1, n=801))  # 40 s logged
    assert s["duration"].iloc[0] == pytest.approx(30.0) and s["n_steps"].iloc[0] == 601
