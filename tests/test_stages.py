"""Ball and peg stages, failure categories and the count statistics, on hand-built inputs whose answers are
known: trajectories built step by step (where the ball / peg is, whether the hand touches it, when a taxel
fires, how fast it moves), summaries with known categories, and proportions whose Wilson interval and Fisher p
are published values; then the report's stage, failure and by-seed tables from small hand-built logs, and one
scripted-expert trial per task through the real simulator and the rollout."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from tacit_pipeline.evaluation import metrics as ev
from tacit_pipeline.evaluation.failures import failure_category, last_stage
from tacit_pipeline.evaluation.report.config import ReportConfig
from tacit_pipeline.evaluation.report.render import render_report
from tacit_pipeline.evaluation.report.stage_tables import (
    count_cell,
    p_cell,
    table_controls_by_seed,
    table_failures,
    table_stages,
)
from tacit_pipeline.evaluation.statistics import fisher_exact_p, wilson_interval
from tacit_pipeline.evaluation.trial_log import log_stage_columns
from tacit_pipeline.sim.config import TaskConfig
from tacit_pipeline.sim.tasks import (
    BALL_STAGES,
    PEG_STAGES,
    STAGE_CHAINS,
    stage_frames,
    stage_metrics,
    success_over,
    target_xy,
)

CFG = TaskConfig()
FPS = 20.0
BALL0 = np.array([0.52, 0.04, CFG.ball_radius])
PEG0 = np.array([0.52, 0.04, CFG.peg_half[2]])
BASKET = np.array(CFG.basket_center_xy)
HOLE = target_xy("peg", CFG)


class Trajectory:
    """A one-object trajectory written segment by segment: ``at(t0, t1, xyz=..., contact=..., tactile=...,
    speed=...)`` sets frames t0..t1-1 (t1 None: to the end); unset frames keep the start pose, no contact, no
    tactile activation and zero speed."""

    def __init__(self, start, T):
        self.pos = np.tile(np.asarray(start, float), (T, 1))
        self.contact = np.zeros(T, bool)
        self.tactile = np.zeros(T, bool)
        self.speed = np.zeros(T)

    def at(self, t0, t1=None, xyz=None, contact=None, tactile=None, speed=None):
        sl = slice(t0, t1)
        for name, v in (("pos", xyz), ("contact", contact), ("tactile", tactile), ("speed", speed)):
            if v is not None:
                getattr(self, name)[sl] = v
        return self

    @property
    def objects(self):
        o = np.zeros((len(self.pos), 1, 7))
        o[:, 0, :3], o[:, 0, 3] = self.pos, 1.0  # upright
        return o

    def stages(self, task):
        return stage_frames(task, self.objects, CFG, contacts=self.contact, tactile=self.tactile, speeds=self.speed)

    def first(self, task):
        """Stage -> first frame reached (None if never)."""
        return {k: (int(np.argmax(v)) if v.any() else None) for k, v in self.stages(task).items()}

    def log(self, task, policy="tacit", trial=0, reached=True):
        """The trial log of this trajectory (INTERFACES.md schema, ``horizon_s`` 30 s), the palm beside the
        object when ``reached``, far from it otherwise."""
        T = len(self.pos)
        palm = self.pos + ([0.0, 0.0, 0.05] if reached else [0.4, 0.4, 0.4])
        df = pd.DataFrame({"task": task, "policy": policy, "seed": 1, "trial": trial, "placement": 0, "session": 0,
                           "step": np.arange(T), "time": np.arange(T) / FPS, "tactile_now": self.tactile,
                           "tactile_active": np.logical_or.accumulate(self.tactile), "hand_contact": self.contact,
                           "obj_speed": self.speed, "horizon_s": 30.0})
        for name, v in (("palm", palm), ("obj", self.pos), ("tip0", palm), ("tip1", palm), ("tip2", palm)):
            for i, a in enumerate("xyz"):
                df[f"{name}_{a}"] = v[:, i]
        for i, q in enumerate("wxyz"):
            df[f"obj_q{q}"] = self.objects[:, 0, 3 + i]
        for name, col in log_stage_columns(task, df, CFG).items():
            df[name] = col
        df["success"] = bool(df[f"stage_{BALL_STAGES[-1] if task == 'ball' else PEG_STAGES[-1]}"].iloc[-1])
        return df


def ball_lift(T=100):
    """Touched at 10 (one taxel fires; the hand touches from then on), pressed 5 mm up at 10-14 (under the
    10 mm grasp rise), off the table by 20 mm at 15 (grasped), 150 mm up at 20 (lifted)."""
    return (Trajectory(BALL0, T).at(10, 13, tactile=True).at(10, contact=True, speed=0.1)
            .at(10, 15, xyz=BALL0 + [0, 0, 0.005]).at(15, 20, xyz=BALL0 + [0, 0, 0.02])
            .at(20, xyz=BALL0 + [0, 0, 0.15]))


def ball_placed():
    """ball_lift, then 50 mm from the basket centre 150 mm up at 30 (over the basket), held inside the basket
    and still moving at 40-49, let go at 50 resting inside (released inside), still from 50 on: the success
    streak runs 50..59, so placed at 59."""
    inside = np.r_[BASKET, CFG.basket_wall_thickness + CFG.ball_radius]
    return (ball_lift().at(30, xyz=np.r_[BASKET + [0.05, 0.0], BALL0[2] + 0.15]).at(40, xyz=inside)
            .at(50, contact=False, speed=0.0))


def test_ball_placed_reaches_every_stage_in_order():
    t = ball_placed()
    assert t.first("ball") == {"touched": 10, "grasped": 15, "lifted": 20, "over_basket": 30,
                               "released_inside": 50, "placed": 59}
    flags = t.stages("ball")
    assert all(np.all(np.diff(v.astype(int)) >= 0) for v in flags.values())  # monotone: reached by that step
    assert stage_metrics("ball", t.objects, CFG, contacts=t.contact, tactile=t.tactile, speeds=t.speed) == {
        s: True for s in BALL_STAGES}
    # placed is the success rule itself: success_over on the same poses and speeds agrees, and one frame less
    # of stillness (the streak one short) is no success and no placed
    assert success_over("ball", t.objects, t.speed, CFG)
    short = t.objects[:59]
    assert not success_over("ball", short, t.speed[:59], CFG)
    assert not stage_metrics("ball", short, CFG, contacts=t.contact[:59], tactile=t.tactile[:59],
                             speeds=t.speed[:59])["placed"]


def test_ball_lifted_and_dropped_outside_the_basket():
    t = ball_lift().at(30, xyz=BALL0, contact=False, speed=0.0)  # let go at its start, far from the basket
    assert t.first("ball") == {"touched": 10, "grasped": 15, "lifted": 20, "over_basket": None,
                               "released_inside": None, "placed": None}
    s = ev.summarise_trials(t.log("ball")).iloc[0]
    assert not s["success"] and s["last_stage"] == "lifted" and s["failure"] == "not_completed"
    assert s["t_lifted"] == pytest.approx(20 / FPS) and np.isnan(s["t_over_basket"])
    assert not s["held_at_end"]  # let go on the table


def test_ball_carried_over_the_basket_and_dropped_beside_it():
    beside = np.r_[BASKET + [CFG.basket_inner_half[0] + 0.06, 0.0], BALL0[2]]  # outside the basket's walls
    t = ball_lift().at(30, xyz=np.r_[BASKET + [0.05, 0.0], BALL0[2] + 0.15]).at(40, xyz=beside, contact=False,
                                                                                 speed=0.0)
    assert t.first("ball")["over_basket"] == 30
    assert t.first("ball")["released_inside"] is None and t.first("ball")["placed"] is None
    assert ev.summarise_trials(t.log("ball")).iloc[0]["last_stage"] == "over_basket"


def test_ball_over_the_basket_needs_the_lift_and_the_radius():
    far = np.r_[BASKET + [CFG.over_basket_radius + 0.01, 0.0], BALL0[2] + 0.15]  # lifted, 110 mm from its centre
    assert ball_lift().at(30, xyz=far).first("ball")["over_basket"] is None
    low = np.r_[BASKET + [0.05, 0.0], BALL0[2] + 0.02]  # over the basket but only 20 mm up: not lifted
    t = (Trajectory(BALL0, 60).at(10, 13, tactile=True).at(10, contact=True).at(15, xyz=BALL0 + [0, 0, 0.02])
         .at(30, xyz=low))
    assert t.first("ball")["grasped"] == 15 and t.first("ball")["lifted"] is None
    assert t.first("ball")["over_basket"] is None


def test_ball_stages_are_sequential():
    # lifted in contact but no taxel ever fires: not touched, so nothing after it either
    t = ball_lift().at(0, tactile=False)
    assert not any(v.any() for v in t.stages("ball").values())
    # released inside the basket before any grasp (e.g. knocked in): not counted; but the success rule is its own
    knocked = Trajectory(BALL0, 40).at(10, xyz=np.r_[BASKET, CFG.basket_wall_thickness + CFG.ball_radius])
    f = knocked.first("ball")
    assert f["released_inside"] is None and f["placed"] == 19


def peg_lift(T=600):
    """Touched at 100, grasped at 120 (15 mm up, under the 20 mm of "moved"), lifted 100 mm at 150 (moved there),
    over the hole's opening 100 mm up from 300 (above the hole), held throughout."""
    over = np.r_[HOLE + [0.01, 0.01], PEG0[2] + 0.10]
    return (Trajectory(PEG0, T).at(100, 103, tactile=True).at(100, contact=True, speed=0.1)
            .at(120, xyz=PEG0 + [0, 0, 0.015]).at(150, xyz=PEG0 + [0, 0, 0.10]).at(300, xyz=over))


def test_peg_inserted_late_in_the_horizon():
    inserted = np.r_[HOLE + [0.01, 0.01], CFG.fixture_height - 0.03 + CFG.peg_half[2]]  # bottom 30 mm in
    t = peg_lift().at(560, xyz=inserted, speed=0.0)  # lowered at 28 s, still: streak 560..569
    assert t.first("peg") == {"touched": 100, "grasped": 120, "lifted": 150, "moved": 150, "above_hole": 300,
                              "inserted": 569}
    s = ev.summarise_trials(t.log("peg")).iloc[0]
    assert s["success"] and s["failure"] == "success" and s["last_stage"] == "inserted"
    assert s["t_inserted"] == pytest.approx(569 / FPS) and s["t_inserted"] > 0.9 * 30.0
    assert s["held_at_end"]  # still in the hand, 20 mm off the table: a success all the same


def test_peg_held_above_the_hole_until_the_horizon_ran_out():
    s = ev.summarise_trials(peg_lift().log("peg")).iloc[0]
    assert not s["success"] and s["last_stage"] == "above_hole"
    assert s["held_at_end"] and s["failure"] == "out_of_time_holding"


def test_peg_pushed_is_moved_but_not_grasped():
    t = Trajectory(PEG0, 200).at(50, 52, tactile=True).at(50, contact=True).at(60, xyz=PEG0 + [0.05, 0, 0])
    f = t.first("peg")
    assert f["touched"] == 50 and f["moved"] == 60 and f["grasped"] is None and f["above_hole"] is None
    s = ev.summarise_trials(t.log("peg")).iloc[0]
    assert s["moved"] and s["stage_moved"]  # the summary's Table VI measure and the stage agree
    assert s["last_stage"] == "touched" and s["failure"] == "not_secured"
    assert ev.summarise_trials(t.log("peg", reached=False)).iloc[0]["failure"] == "wrong_location"


def test_peg_above_the_hole_needs_its_opening():
    off = np.r_[HOLE + [CFG.fixture_hole_half + 0.002, 0.0], PEG0[2] + 0.10]
    assert peg_lift().at(300, xyz=off).first("peg")["above_hole"] is None


def test_stage_inputs_are_checked_in_one_line():
    t = ball_placed()
    with pytest.raises(ValueError, match="field contacts: expected \\(100,\\)"):
        stage_metrics("ball", t.objects, CFG, tactile=t.tactile, speeds=t.speed)
    with pytest.raises(ValueError, match="field speeds"):
        stage_frames("peg", t.objects, CFG, contacts=t.contact, tactile=t.tactile, speeds=t.speed[:5])
    with pytest.raises(ValueError, match="column 'obj_speed': missing"):
        log_stage_columns("ball", t.log("ball").drop(columns="obj_speed"), CFG)


# --------------------------------------------------------------------------- categories and statistics


@pytest.mark.parametrize("reached, success, stages, held, expected", [
    (True, True, {"grasped": True}, True, "success"),
    (False, False, {"grasped": True}, True, "wrong_location"),  # pre-arrival, whatever happened later
    (True, False, {"grasped": False}, False, "not_secured"),
    (True, False, {"grasped": True}, True, "out_of_time_holding"),
    (True, False, {"grasped": True}, False, "not_completed"),
    (True, False, {}, None, "unstaged"),  # a log without the stages
    (True, False, {"grasped": True}, None, "unstaged"),  # ... or without the contacts
])
def test_failure_category(reached, success, stages, held, expected):
    assert failure_category("ball", reached, success, stages, held) == expected


def test_failure_category_of_the_benchmark_tasks():
    assert failure_category("cube", True, False, {"cube1_lift_or_stack": True}, False) == "not_completed"
    assert failure_category("fruit", True, False, {"orange_lifted": False, "lime_lifted": True}, True) == \
        "out_of_time_holding"
    assert failure_category("handover", True, False, {"jug_lifted": False}, False) == "not_secured"
    assert last_stage("cube", {"cube1_lift_or_stack": True, "cube1_stack": True,
                               "cube2_lift_or_stack": False}) == "cube1_stack"
    assert last_stage("peg", {s: False for s in STAGE_CHAINS["peg"]}) == "none"
    assert last_stage("peg", {"touched": True}) is None  # the chain's other stages not logged


def test_wilson_interval_known_values():
    # Wilson score intervals at 95 % (z = 1.96), published values: 0/30 -> [0, 11.35 %], 6/30 -> [9.51, 37.31 %],
    # 30/30 -> [88.65, 100 %]
    for (k, n), (lo, hi) in {(0, 30): (0.0, 0.11351), (6, 30): (0.09505, 0.37306),
                             (30, 30): (0.88649, 1.0)}.items():
        assert wilson_interval(k, n) == pytest.approx((lo, hi), abs=5e-5)
    assert wilson_interval(6, 30, ev.EvalConfig(count_confidence=0.99))[1] > 0.37306  # the level is read
    with pytest.raises(ValueError, match="expected 0 <= k <= n"):
        wilson_interval(31, 30)


def test_fisher_exact_p_against_scipy():
    p = fisher_exact_p(18, 30, 8, 30)  # TACIT lifted 18/30 against A2's 8/30
    assert p == pytest.approx(0.0182, abs=1e-4)
    assert p == scipy.stats.fisher_exact([[18, 12], [8, 22]]).pvalue
    assert fisher_exact_p(8, 30, 18, 30) == pytest.approx(p)  # two-sided: symmetric
    assert fisher_exact_p(0, 30, 0, 30) == 1.0


# --------------------------------------------------------------------------- report tables

RCFG = ReportConfig(eval=ev.EvalConfig(n_resamples=200))


def summary_rows():
    """Hand-built ball summaries: TACIT 6 trials (2 placed; failed: held over the basket at the end, lifted then
    let go, touched only, not reached), A2 4 trials (2 not reached, 2 reached, one touched), A1 none."""
    rows = []

    def add(policy, success, reach, last, failure, held=False):
        rows.append(dict(task="ball", policy=policy, seed=1, trial=len(rows), placement=0, success=success,
                         reach=reach, last_stage=last, failure=failure, held_at_end=held))
    add("tacit", True, True, "placed", "success")
    add("tacit", True, True, "placed", "success")
    add("tacit", False, True, "over_basket", "out_of_time_holding", True)
    add("tacit", False, True, "lifted", "not_completed")
    add("tacit", False, True, "touched", "not_secured")
    add("tacit", False, False, "none", "wrong_location")
    add("a2_vt_fusion", False, False, "none", "wrong_location")
    add("a2_vt_fusion", False, False, "none", "wrong_location")
    add("a2_vt_fusion", False, True, "touched", "not_secured")
    add("a2_vt_fusion", False, True, "none", "not_secured")
    return pd.DataFrame(rows)


def test_failure_table_counts_by_last_stage_and_category():
    t = table_failures(summary_rows(), "ball", RCFG)
    tacit, a2 = t.loc["TACIT"], t.loc["A2 3D VT fusion"]
    assert (tacit["Trials"], tacit["Success"], a2["Trials"], a2["Success"]) == ("6", "2", "4", "0")
    assert [tacit[f"Last: {s}"] for s in ("none", "touched", "grasped", "lifted", "over the basket",
                                          "released inside")] == ["1", "1", "0", "1", "1", "0"]
    assert "Last: placed" not in t  # the success rule: never a failed trial's last stage
    assert [a2[f"Last: {s}"] for s in ("none", "touched")] == ["3", "1"]
    assert [tacit[c] for c in ("Wrong location (pre-arrival)", "Reached, not secured", "Secured, not placed",
                               "Out of time, still holding")] == ["1", "1", "1", "1"]
    assert [a2[c] for c in ("Wrong location (pre-arrival)", "Reached, not secured")] == ["2", "2"]
    assert (t.loc["A1 DP3"] == "—").all()
    assert "Last: not logged" not in t and "Post-arrival, stages not logged" not in t  # no trial needs them


def test_stage_table_counts_intervals_and_fisher_p():
    # lifted 18/30 for TACIT, 8/30 for A2: the table prints both counts with their Wilson intervals, and p
    rows = [dict(task="ball", policy=p, seed=1, trial=j, placement=j % 5, reach=True, success=False,
                 stage_touched=True, stage_lifted=j < k)
            for p, k in (("tacit", 18), ("a2_vt_fusion", 8)) for j in range(30)]
    t = table_stages(pd.DataFrame(rows), "ball", RCFG)
    lo, hi = wilson_interval(18, 30)
    assert t.loc["lifted", "TACIT"] == f"18/30 ({100 * lo:.0f}–{100 * hi:.0f} %)" == "18/30 (42–75 %)"
    assert t.loc["lifted", "A2 3D VT fusion"] == "8/30 (14–44 %)"  # [14.2 %, 44.5 %]
    assert t.loc["lifted", "p, TACIT vs. A2 3D VT fusion"] == "0.018"
    assert t.loc["touched", "p, TACIT vs. A2 3D VT fusion"] == "1.000"
    assert t.loc["lifted", "A1 DP3"] == "—" and t.loc["lifted", "p, TACIT vs. A1 DP3"] == "—"
    assert t.loc["grasped", "TACIT"] == "—"  # a stage these logs do not carry
    assert list(t.index) == ["reached", "touched", "grasped", "lifted", "over the basket", "released inside",
                             "placed"]


def test_table_vi_by_seed_with_intervals_and_p():
    rows = [dict(task="ball", split="primary", policy=p, seed=seed, trial=j, placement=j % 5, reach=j < r,
                 success=j < k, moved=False)
            for p, seed, r, k in (("tacit", 1, 30, 20), ("a2_vt_fusion", 1, 4, 3), ("tacit", 2, 27, 15))
            for j in range(30)]
    t = table_controls_by_seed(pd.DataFrame(rows), RCFG)
    assert t.loc["Ball placed, seed 1", "TACIT"] == count_cell(20, 30)
    assert t.loc["Ball placed, seed 1", "p, TACIT vs. A2 3D VT fusion"] == p_cell(fisher_exact_p(20, 30, 3, 30))
    assert t.loc["Ball placed, seed 2", "TACIT"] == "15/30 (33–67 %)"
    assert t.loc["Ball placed, seed 2", "p, TACIT vs. A2 3D VT fusion"] == "—"  # A2 seed 2 not run
    assert t.loc["Ball reached, seed 3", "TACIT"] == "—"


def test_report_renders_stage_and_failure_tables_from_logs(tmp_path):
    """Trial logs carrying the stage columns (hand-built trajectories, as the rollout writes them) -> the report
    has a stage table and a failure table for ball, primary and held-out."""
    placed, dropped = ball_placed(), ball_lift().at(30, xyz=BALL0, contact=False, speed=0.0)
    logs = [placed.log("ball", "tacit", 0), placed.log("ball", "tacit", 1), dropped.log("ball", "tacit", 2),
            dropped.log("ball", "a2_vt_fusion", 0), dropped.log("ball", "a2_vt_fusion", 1, reached=False)]
    held = dropped.log("ball", "tacit", 3).assign(split="heldout", placement=-1)
    log = pd.concat([lg.assign(split="primary") for lg in logs] + [held], ignore_index=True)
    out = render_report(log, None, tmp_path / "rep", RCFG)
    md = out["markdown"]
    for title in ("## Stages: ball, primary", "## Failures: ball, primary", "## Stages: ball, held-out",
                  "## Failures: ball, held-out", "## Table VI by training seed"):
        assert title in md
    st = pd.read_csv(tmp_path / "rep" / "table_stages_ball.csv", index_col=0)
    assert st.loc["placed", "TACIT"].startswith("2/3 ") and st.loc["lifted", "A2 3D VT fusion"].startswith("2/2 ")
    assert st.loc["reached", "A2 3D VT fusion"].startswith("1/2 ")
    fl = pd.read_csv(tmp_path / "rep" / "table_failures_ball.csv", index_col=0, dtype=str)
    assert fl.loc["TACIT", "Last: lifted"] == "1" and fl.loc["TACIT", "Secured, not placed"] == "1"
    assert fl.loc["A2 3D VT fusion", "Wrong location (pre-arrival)"] == "1"
    hf = pd.read_csv(tmp_path / "rep" / "table_failures_ball_heldout.csv", index_col=0, dtype=str)
    assert hf.loc["TACIT", "Trials"] == "1" and hf.loc["TACIT", "Last: lifted"] == "1"
    summary = pd.read_csv(tmp_path / "rep" / "trial_summary.csv")
    assert {"t_touched", "t_placed", "last_stage", "failure", "held_at_end"} <= set(summary)


def test_report_of_logs_without_stage_columns_says_so(tmp_path):
    """A log from before the stage columns: its post-arrival failures are 'stages not logged', never guessed."""
    t = ball_lift().at(30, xyz=BALL0, contact=False, speed=0.0)
    log = t.log("ball").drop(columns=[c for c in t.log("ball") if c.startswith("stage_") or c == "hand_contact"])
    s = ev.summarise_trials(log)
    assert s.iloc[0]["failure"] == "unstaged" and pd.isna(s.iloc[0]["last_stage"])
    st = table_stages(s, "ball", RCFG)
    assert st.loc["lifted", "TACIT"] == "—" and st.loc["placed", "TACIT"].startswith("0/1 ")  # placed = success
    f = table_failures(s, "ball", RCFG)
    assert f.loc["TACIT", "Last: not logged"] == "1" and f.loc["TACIT", "Post-arrival, stages not logged"] == "1"


# --------------------------------------------------------------------------- the simulator


class ExpertPolicy:
    """The scripted expert as a closed-loop policy (one action per call), built on the env after its reset."""

    n_action_steps = 1

    def __init__(self, env, seed):
        self.env, self.seed, self.expert = env, seed, None

    def reset(self):
        self.expert = None

    def __call__(self, obs):
        from tacit_pipeline.sim.expert import make_expert

        if self.expert is None:
            self.expert = make_expert(self.env.task, self.env, np.random.default_rng([self.seed, 3]), self.env.config)
        return {"action": np.asarray(self.expert.act())[None, None]}


@pytest.mark.parametrize("task", ["ball", "peg"])
@pytest.mark.slow
def test_expert_trial_passes_every_stage_in_order(task):
    """The scripted expert through ``run_trial`` in the real simulator: the hand contact is logged, every stage
    is reached, the chain in time order, and the success stage turns True at the trial's success step."""
    from tacit_pipeline.evaluation.rollout import RolloutConfig, run_trial
    from tacit_pipeline.sim.env import SimEnv
    from tacit_pipeline.sim.replay import small_camera

    env = SimEnv(task, small_camera())
    assert env.hand_contacts().shape == (1,)
    log = run_trial(env, ExpertPolicy(env, 5), lambda f, c: {}, 2, 5,
                    {"task": task, "policy": "expert", "seed": 1, "trial": 0}, RolloutConfig(horizon_s=30, fps=env.fps))
    assert not log["hand_contact"].iloc[0] and log["hand_contact"].any()
    s = ev.summarise_trials(log).iloc[0]
    names = BALL_STAGES if task == "ball" else PEG_STAGES
    assert s["success"] and all(s[f"stage_{n}"] for n in names)
    times = [s[f"t_{n}"] for n in STAGE_CHAINS[task]]
    assert times == sorted(times)
    assert bool(log[f"stage_{names[-1]}"].iloc[-1]) and not log[f"stage_{names[-1]}"].iloc[-2]  # stopped on success


def test_logs_of_several_tasks_or_versions_concatenated_never_invent_stages():
    """A ball log concatenated with a log that lacks its stage and contact columns (an older run, another
    task): the other trial's empty cells are stages it does not carry, not stages reached."""
    new = ball_placed().log("ball", "tacit", 0)
    old = Trajectory(BALL0, 100).log("ball", "tacit", 1)
    old = old.drop(columns=[c for c in old if c.startswith("stage_") or c == "hand_contact"])
    s = ev.summarise_trials(pd.concat([new, old], ignore_index=True)).set_index("trial")
    assert s.loc[0, "stage_placed"] and s.loc[0, "last_stage"] == "placed"
    assert pd.isna(s.loc[1, "stage_touched"]) and pd.isna(s.loc[1, "last_stage"]) and pd.isna(s.loc[1, "held_at_end"])
    t = table_stages(s.reset_index(), "ball", RCFG)
    assert t.loc["touched", "TACIT"].startswith("1/1 ") and t.loc["reached", "TACIT"].startswith("2/2 ")
